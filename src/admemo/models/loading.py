"""Load any saved policy directory by the backend it records (see ``admemo.models.registry``)."""

from __future__ import annotations

from admemo.models.registry import backend_class, backend_of, known_backends, load_policy, register_backend

__all__ = ["load_policy", "backend_of", "backend_class", "known_backends", "register_backend"]
