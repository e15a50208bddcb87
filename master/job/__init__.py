"""The main job: one robomould co-simulation of a scenario, its checkpoints and its results."""
