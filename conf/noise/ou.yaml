# Ornstein-Uhlenbeck noise, reset at every episode start
kind: ou
theta: 0.15
sigma: 0.2
mu: 0.0
dt: 1.0
