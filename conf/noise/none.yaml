# No exploration noise
kind: none
sigma: 0.0
