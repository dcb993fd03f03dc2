"""``dexrl.hands``: the hand registry (see :mod:`dexrl.models.hands`)."""

from dexrl.models.hands import (  # noqa: F401
    HandSpec,
    HandTableError,
    get,
    load_table,
    names,
    parse_table,
    register,
    register_table,
)
