"""Stage 4, experiments: presets, training runs, evaluations, the grid of a table's runs and its
executors, the archive that carries them across machines, workers and progress.
"""
