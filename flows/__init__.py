"""Prefect flows: wiring of the stages only (logic lives in ragrasp/, tasks wrap it)."""
