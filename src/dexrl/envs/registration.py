"""Gymnasium registration of every registered task (``import dexrl`` runs it; so does
Gymnasium's plugin entry point ``gymnasium.envs``). The ids live in :mod:`dexrl.registry`."""

from __future__ import annotations


def register_envs() -> None:
    from dexrl.registry import register_gym

    register_gym()
