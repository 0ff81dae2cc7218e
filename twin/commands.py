"""Sub-commands beyond simulate and modes: compare, diagnose, demo."""


def add_subcommands(sub, machine_opts):
    pass
