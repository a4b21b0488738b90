"""Diffusion policy planner (torch; extra `policy`)."""
