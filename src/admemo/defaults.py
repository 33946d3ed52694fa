"""Default constants of the recipe, defined once (Sec. 4.1 of the paper; docs/design.md).

Every config dataclass, function signature and docstring that needs one of these imports it from
here; no other module writes the literal.
"""

TEMPERATURE = 0.6
"""Sampling temperature of every rollout (training RL, evaluation, the streaming agent)."""
TOP_P = 0.98
"""Nucleus (top-p) sampling threshold."""
WINDOW = 50
"""Memory horizon T: the most memory entries a prompt shows (eval default T = 50)."""
ROLLOUTS = 6
"""K: rollouts per clip (the RL group size and the number of evaluated predictions per keyframe)."""
MAX_NEW_TOKENS = 64
"""Most tokens generated per response (one driving step, one answer)."""
