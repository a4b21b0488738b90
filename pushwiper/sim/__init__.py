"""pymunk stain proxy."""
