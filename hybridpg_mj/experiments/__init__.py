"""Experiments: the paper's figures as configurations, runs and result files."""


def cli_commands() -> list:
    """``register(subparsers)`` functions of the experiment subcommands."""
    from hybridpg_mj.experiments import commands, sweep

    return [lambda sub: commands.register(sub, "pendulum"),
            lambda sub: commands.register(sub, "synthetic"),
            lambda sub: commands.register(sub, "mismatch"),
            lambda sub: commands.register(sub, "landscape"),
            sweep.register_sweep, commands.register_plot]
