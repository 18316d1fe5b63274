# dm_control pendulum-swingup, state observations, 1000-frame episodes
suite: dm_control
id: pendulum-swingup
