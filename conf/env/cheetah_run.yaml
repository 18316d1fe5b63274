# dm_control cheetah-run, state observations, 1000-frame episodes
suite: dm_control
id: cheetah-run
