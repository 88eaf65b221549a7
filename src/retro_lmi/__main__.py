"""``python -m retro_lmi``: the ``retro-lmi`` command line."""

from retro_lmi.cli import main

main()
