"""The ``admemo`` command line."""
