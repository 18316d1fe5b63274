# Pixel networks (supplement 7): 3 conv layers of 32 filters, no pooling, then 2 fully
# connected layers of 200 units; final layers U[-3e-4, 3e-4]. The action joins the critic
# at its first fully connected layer; batch norm on the conv layers (and the actor's).
kind: conv
filters: 32
conv_layers: 3
hidden_sizes: [200, 200]
batch_norm: true
final_init: 3.0e-4
bn_output: false  # mlp only: conv actors have no batch norm before their tanh
