# dm_control reacher-easy, state observations, 1000-frame episodes
suite: dm_control
id: reacher-easy
