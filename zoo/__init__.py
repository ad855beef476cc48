"""The zoo: train, evaluate and compare agents against Stable-Baselines3 baselines.

Today it holds the demo (`python -m zoo.demo`); the train / evaluate / compare commands
come with the zoo issue.
"""
