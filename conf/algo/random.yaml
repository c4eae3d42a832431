# Scripted reference (no training): uniform over each UAV's allowed actions.
name: random
