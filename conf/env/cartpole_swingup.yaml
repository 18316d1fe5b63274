# dm_control cartpole-swingup, state observations, 1000-frame episodes
suite: dm_control
id: cartpole-swingup
