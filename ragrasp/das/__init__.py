"""DAS (placeholder)."""
