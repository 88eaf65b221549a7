"""Versioned JSON formats: ``retro-lmi/system@1`` and ``retro-lmi/gains@1``.

System::

    {"format": "retro-lmi/system@1", "name": "...", "dt": null,
     "subsystems": [{"id": "s1", "A": [[..]], "L": [[..]], "W": [[..]], "C": [[..]],
                     "B": .., "Z": .., "U": .., "E": .., "D": ..}],   (B Z U E D optional)
     "couplings": [{"to": "s1", "from": "s2", "M": [[..]]}]}

``dt`` is the time base: absent or null for continuous time (``x' = A x + L v + B r``),
the sampling period in seconds for discrete time (``x[k+1] = A x[k] + L v[k] + B r[k]``;
the output and interconnection equations are the same). Any other top-level key is
refused (a misspelt ``"dt"`` must not silently give a continuous network).

Gains::

    {"format": "retro-lmi/gains@1", "gains": {"s1": [[..]], ...}}

each ``H_i`` of shape ``n_i x l_i`` in the sign convention ``H_i (y_hat_i - y_i)``
(so that ``A_i + H_i C_i`` is Hurwitz). Optional keys ``design`` and ``meta`` are kept.

Readers reject, with a message naming the file, the subsystem, the key and the shapes:
unknown format versions, missing required keys, non-numeric, non-finite or too large
entries (:data:`~retro_lmi.numerics.MAX_INPUT_MAGNITUDE`), inconsistent shapes, couplings
that name unknown subsystems, duplicate ids. Every such error is a
:class:`~retro_lmi.exceptions.BadInputError` (a ``ValueError``); a file that cannot be
read or written raises an ``OSError`` whose message names the user's path.

Writers write atomically (a temporary file renamed over the target), so an existing
file is never left half-written. They never create folders: a missing parent folder is
an error (a mistyped path must not "succeed"), and an error names the target, never the
hidden temporary file.

The package, one concept per module (every name is re-exported here, so
``from retro_lmi.io import X`` is the import to use):

* :mod:`~retro_lmi.io.files`: the one atomic writer, output-path checks, the JSON reader;
* :mod:`~retro_lmi.io.matrices`: the format-version check and the matrix readers;
* :mod:`~retro_lmi.io.system_format`: ``retro-lmi/system@1``;
* :mod:`~retro_lmi.io.gains_format`: ``retro-lmi/gains@1`` (also from a design);
* :mod:`~retro_lmi.io.examples`: the bundled example systems.

What a user passes for a network or gains becomes a network and ``{id: H_i}`` in one
place each: :func:`as_network` (a ``Network``, a ``FeederModel``, a ``SubNetwork``, the
path of a system file) and :func:`as_gains` (a ``Design`` or ``{id: H_i}``); anything
else is a ``TypeError`` naming the parameter.
"""

from __future__ import annotations

# the standard modules the writers use, reachable as before (tests patch
# ``retro_lmi.io.os.replace``, ``retro_lmi.io.tempfile.mkstemp``, ``retro_lmi.io.json``)
import json as json
import os as os
import tempfile as tempfile

from .examples import example_names, example_path, load_example
from .files import check_output_path, write_atomic, write_json_atomic
from .gains_format import (
    GAINS_FORMAT,
    as_gains,
    check_gains,
    design_to_gains_dict,
    gains_from_dict,
    gains_to_dict,
    read_gains,
    write_gains,
)
from .gains_format import DesignLike as DesignLike
from .system_format import (
    SYSTEM_FORMAT,
    as_network,
    read_system,
    system_from_dict,
    system_to_dict,
    write_system,
)
from .system_format import HasNetwork as HasNetwork
from .system_format import NetworkLike as NetworkLike

__all__ = [
    "GAINS_FORMAT",
    "SYSTEM_FORMAT",
    "as_gains",
    "as_network",
    "check_gains",
    "check_output_path",
    "design_to_gains_dict",
    "example_names",
    "example_path",
    "gains_from_dict",
    "gains_to_dict",
    "load_example",
    "read_gains",
    "read_system",
    "system_from_dict",
    "system_to_dict",
    "write_atomic",
    "write_gains",
    "write_json_atomic",
    "write_system",
]
