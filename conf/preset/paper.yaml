# @package _global_
# The paper's settings: what the other groups' defaults already are. Nothing to change.
