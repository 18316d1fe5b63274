# dm_control cartpole-balance, state observations, 1000-frame episodes
suite: dm_control
id: cartpole-balance
