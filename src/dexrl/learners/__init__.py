"""Learners: PPO + LSTM + asymmetric critic on rsl_rl (SPEC.md §1)."""
