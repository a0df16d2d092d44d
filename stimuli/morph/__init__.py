"""Segmentation into primitives, space-time correspondence, registration, weight schedules, the morph model
(model.py) and the five methods (methods.py)."""
