"""Plugins folder, installed as pushwiper.baselines."""
