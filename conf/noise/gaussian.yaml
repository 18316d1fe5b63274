# Independent Gaussian noise on each action dimension
kind: gaussian
sigma: 0.1
