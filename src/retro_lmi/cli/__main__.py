"""``python -m retro_lmi.cli``: the ``retro-lmi`` command line (as ``python -m retro_lmi``)."""

from retro_lmi.cli import main

main()
