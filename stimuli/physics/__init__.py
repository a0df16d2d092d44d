"""Physical and artifact checks: de Leva body model, ZMP, foot contacts, artifact metrics, validation."""
