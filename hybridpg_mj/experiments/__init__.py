"""Experiments: the paper's figures as configurations, runs and result files."""


def cli_commands() -> list:
    """``register(subparsers)`` functions of the experiment subcommands."""
    from hybridpg_mj.experiments import commands

    return [commands.register_pendulum, commands.register_synthetic,
            commands.register_landscape]
