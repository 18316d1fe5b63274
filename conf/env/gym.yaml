# any gymnasium id with a bounded Box action space: env=gym env.id=HalfCheetah-v5
suite: gym
id: ???
