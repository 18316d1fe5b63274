# dm_control walker-walk, state observations, 1000-frame episodes
suite: dm_control
id: walker-walk
