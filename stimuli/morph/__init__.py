"""Segmentation into primitives, space-time correspondence, registration, weight schedules, the five methods."""
