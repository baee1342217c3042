"""The ``lfe`` command: one thin module per subcommand, installed as ``lfe_vision.tools``."""
