"""Preset loading: TOML files validated into typed dataclasses."""
