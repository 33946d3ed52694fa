"""``admemo reproduce``: the paper's tables from scratch, as a graph of resumable stages.

Modules (each imports only those listed before it):

- :mod:`~admemo.reproduce.stages`: the stage runner (a graph of named stages, ``.done`` markers, worker processes);
- :mod:`~admemo.reproduce.estimates`: each kind of stage's estimated seconds (the runner's order only);
- :mod:`~admemo.reproduce.overrides`: typed override objects of the stage configs (``SFT(...)``, ``RL(...)``, ...);
- :mod:`~admemo.reproduce.presets`: the presets of both worlds (quick, standard, seeds, full);
- :mod:`~admemo.reproduce.rows`: the tables' rows, each defined once with its run and eval tag;
- :mod:`~admemo.reproduce.allway` / :mod:`~admemo.reproduce.allway_report`: the all-way-stop stages and report;
- :mod:`~admemo.reproduce.general` / :mod:`~admemo.reproduce.general_report`: the general-driving stages and report;
- :mod:`~admemo.reproduce.command`: ``ReproduceConfig`` (the command's flags), the worlds, :func:`reproduce`.
"""

from admemo.reproduce.command import ReproduceConfig, reproduce

__all__ = ["ReproduceConfig", "reproduce"]
