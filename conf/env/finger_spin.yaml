# dm_control finger-spin, state observations, 1000-frame episodes
suite: dm_control
id: finger-spin
