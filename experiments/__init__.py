"""Presets: one module per paper experiment. Each module defines `PRESETS: dict[str, dict]`
mapping a preset name to config overrides (see nfsac_jax.config.Config for the fields)."""
