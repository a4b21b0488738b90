"""Plugins folder, installed as pushwiper.executors."""
