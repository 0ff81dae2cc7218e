"""Outputs: JSON reports and Rerun recordings."""
