"""Library messages name parameters, only the command line names flags.

The library writes an option as ``name=VALUE`` (``root=``, ``model='ac'``,
``dg_from_sgen=True``); the CLI's error handler and its text output turn each into the
flag of :data:`retro_lmi.cli.common.SETTING_FLAGS` (the one table), so the same refusal
reads ``use model='ac'`` from Python and ``use --model ac`` from ``retro-lmi grid``.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import typer

from retro_lmi.cli import app
from retro_lmi.cli.common import SETTING_FLAGS, _flag_words

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize(("text", "want"), [
    ("rerun with budget=600", "rerun with --budget 600"),
    ("rerun with budget=600.", "rerun with --budget 600."),
    ("use method='certificate' or method=\"exact\"", "use --method certificate or --method exact"),
    ("give dg_params=, dg_buses= or dg_from_sgen=True", "give --dg-params, --dg-buses or "
                                                          "--dg-from-sgen"),
    ("(root=)", "(--root)"),
    ("raise max_memory=4GB; jobs=2", "raise --max-memory 4GB; --jobs 2"),
    ("pass asymmetric='average' to", "pass --asymmetric average to"),
    ("rerun with checkpoint='my run.json'", "rerun with --checkpoint 'my run.json'"),
    # not a parameter form: unchanged
    ("the model is radial; budget 600 s; max_memory = 1 GiB", "the model is radial; budget "
                                                             "600 s; max_memory = 1 GiB"),
    ("ReportOptions.budget_s=3 and xmodel='a'", "ReportOptions.budget_s=3 and xmodel='a'"),
    ("kappa_var_per_v2=0.1", "kappa_var_per_v2=0.1"),
])
def test_flag_words(text: str, want: str) -> None:
    assert _flag_words(text) == want


def _all_flags() -> set[str]:
    """Every long option of every command of the app."""
    group = typer.main.get_command(app)
    out: set[str] = set()
    for cmd in group.commands.values():  # type: ignore[attr-defined]
        for param in cmd.params:
            out.update(o for o in getattr(param, "opts", []) if o.startswith("--"))
            out.update(o for o in getattr(param, "secondary_opts", []) if o.startswith("--"))
    return out


#: Parameters whose flag the table names before any command has it: ``RunSettings.test``
#: (the detection test) has no ``--test`` option yet.
NOT_YET = {"test"}


def test_every_flag_of_the_table_exists() -> None:
    """The table names real flags (``--disconnect/--reconnect`` is two of them)."""
    flags = _all_flags()
    for name, flag in SETTING_FLAGS.items():
        if name in NOT_YET:
            continue
        for one in flag.split("/"):
            assert one in flags, (name, one)


# ------------------------------------------------------------------ the grid builder
pp = pytest.importorskip("pandapower")


def _gen_net():
    """A 0.4 kV feeder with a PV generator (LinDistFlow cannot hold its voltage)."""
    net = pp.create_empty_network()
    b0 = pp.create_bus(net, 0.4, name="B0")
    pp.create_ext_grid(net, b0)
    prev = b0
    for k in (1, 2):
        b = pp.create_bus(net, 0.4, name=f"C{k}")
        pp.create_line_from_parameters(net, prev, b, length_km=0.1, r_ohm_per_km=0.3,
                                       x_ohm_per_km=0.08, c_nf_per_km=0.0, max_i_ka=1.0)
        pp.create_load(net, b, p_mw=0.01, q_mvar=0.003)
        prev = b
    x = pp.create_bus(net, 0.4, name="X")
    pp.create_line_from_parameters(net, b0, x, length_km=0.1, r_ohm_per_km=0.3,
                                   x_ohm_per_km=0.08, c_nf_per_km=0.0, max_i_ka=1.0)
    pp.create_gen(net, x, p_mw=0.005, vm_pu=1.0)
    return net


def test_grid_refusal_names_the_parameter_in_python_and_the_flag_in_the_cli(tmp_path):
    from grid_helpers import assert_bad_input, run

    from retro_lmi.exceptions import BadInputError
    from retro_lmi.grids import feeder_from_pandapower

    net = _gen_net()
    with pytest.raises(BadInputError, match=r"use model='ac'$") as err:
        feeder_from_pandapower(net, ["C1", "C2"], model="lindistflow")
    assert "--" not in str(err.value)
    path = tmp_path / "gen.json"
    pp.to_json(net, str(path))
    line = assert_bad_input(run("grid", path, "--dg-buses", "C1,C2", "--model",
                                "lindistflow"))
    assert line.endswith("use --model ac"), line
    assert "model='ac'" not in line


def test_grid_notes_name_parameters_and_the_cli_prints_flags(tmp_path):
    """The --dg-from-sgen note: ``dg_from_sgen=True`` in the model (and in --json, the
    library's words), ``--dg-from-sgen`` in the text output."""
    from grid_helpers import grid_json, run

    from retro_lmi.grids import feeder_from_pandapower

    net = _gen_net()
    net.gen.loc[:, "in_service"] = False
    for b in ("C1", "C2"):
        pp.create_sgen(net, int(net.bus.index[net.bus.name == b][0]), p_mw=0.004,
                       sn_mva=0.02)
    fm = feeder_from_pandapower(net, dg_from_sgen=True)
    notes = " ".join(fm.notes)
    assert "(dg_from_sgen=True)" in notes and "--" not in notes.replace("--dg", "")
    assert "--dg-from-sgen" not in notes
    path = tmp_path / "sgen.json"
    pp.to_json(net, str(path))
    res = run("grid", path, "--dg-from-sgen")
    assert res.exit_code == 0, res.stderr
    assert re.search(r"note: DGs at the 2 buses of the in-service sgens \(--dg-from-sgen\)",
                     res.stdout), res.stdout
    summary = grid_json(run("grid", path, "--dg-from-sgen", "--json"))
    assert any("(dg_from_sgen=True)" in n for n in summary["notes"])


def test_grid_library_messages_name_no_flags():
    """No message string of the grid builders names a command-line flag."""
    flag = re.compile(r"""["'][^"'\n]*(?<![\w`])--[a-z][a-z-]+""")
    for path in sorted((ROOT / "src" / "retro_lmi" / "grids").glob("*.py")):
        code = path.read_text(encoding="utf-8")
        body = re.sub(r'"""[\s\S]*?"""', "", code)  # docstrings may cite the command
        hits = [m.group(0) for m in flag.finditer(body)]
        assert not hits, (path.name, hits)
