"""The ``lfe`` command: one thin argparse module per subcommand (entry point ``lfe.console_main``).

The modules parse arguments and call one function of the rooms below; they are not an API.
"""

__all__: list[str] = []  # the command is the interface
