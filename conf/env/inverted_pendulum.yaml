# gymnasium InvertedPendulum-v5 (MuJoCo)
suite: gym
id: InvertedPendulum-v5
