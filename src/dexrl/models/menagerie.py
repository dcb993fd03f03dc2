"""Menagerie hands (registered on import). Placeholder until the Menagerie loader lands."""
