# dm_control hopper-stand, state observations, 1000-frame episodes
suite: dm_control
id: hopper-stand
