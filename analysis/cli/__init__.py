"""Command-line commands of ``analysis``.

Every public module of this package has ``register(commands)``; :mod:`cuelab.cli` discovers
the modules and passes its
:class:`~mca_runtime.cli.registry.CommandRegistry`. Commands add themselves with
``commands.group(NAME).add_parser(...)`` or ``commands.command(...)``; heavy imports happen
inside the handlers so that ``cuelab --help`` stays fast.
"""

GROUPS: dict[str, str] = {}
"""Command groups this package declares (name → one-line help); others may add to them."""
