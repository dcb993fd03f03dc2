"""dexrl: train, evaluate and compare dexterous robot-hand manipulation policies in MuJoCo."""

__version__ = "0.1.0"
