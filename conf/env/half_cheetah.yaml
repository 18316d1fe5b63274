# gymnasium HalfCheetah-v5 (MuJoCo)
suite: gym
id: HalfCheetah-v5
