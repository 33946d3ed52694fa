"""Public alias: ``from admemo.rl import dacapo_advantages`` (implemented in ``admemo.training.rl``)."""

from admemo.training.rl import *  # noqa: F401,F403
from admemo.training.rl import __all__  # noqa: F401
