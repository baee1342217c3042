"""The ``lfe`` command: one thin module per subcommand, installed as ``lfe_vision.tools``.

Public: the command itself (``lfe``, entry point ``lfe_vision.tools.cli:main``); the modules
are argparse front ends of the harness (``sim_render.harness``), not an API.
"""

__all__: list[str] = []  # the command is the interface
