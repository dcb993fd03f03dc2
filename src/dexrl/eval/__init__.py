"""Evaluation protocols, metric tables and plots."""
