# dm_control ball_in_cup-catch, state observations, 1000-frame episodes
suite: dm_control
id: ball_in_cup-catch
