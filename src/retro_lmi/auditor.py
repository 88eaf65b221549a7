"""The independent audit of ``retro-lmi/certificate@1`` files (docs/pages/certificates.md).

A second program, small enough to review in one sitting: it imports nothing of
retro_lmi, reads the system and the certificate itself, rebuilds every matrix as exact
rationals (python-flint ``fmpq_mat``, each stored float is the binary fraction it
denotes) and decides every inequality exactly or in ball arithmetic (``arb_mat``,
``arb``): no solver and no float tolerance. Float arithmetic only ever *proposes*
(a Cholesky factor, a vector); every conclusion is drawn from exact or ball values.

Reading order: the system and its canonical hash (``_canonical``, ``system_sha256``),
its exact matrices (``_Net``: ``I - Z M``, ``A_cl``), the decisions (``_hurwitz``: strict
stability; ``_abscissa_at_most``: ties allowed; ``_pd``/``_psd``: definiteness), the
strongly connected subsets (``_sc_subsets``), one checker per evidence kind
(``_enumeration``, ``_lyapunov``, ``_dissipativity``, ``_aggregate``, ``_compositional``,
``_witness``, ``_check_local``),
and :func:`audit`, which ties them to the statements of docs/pages/certificates.md.

Examples
--------
>>> from retro_lmi.auditor import system_sha256
>>> len(system_sha256({"format": "retro-lmi/system@1", "subsystems": [
...     {"id": "a", "A": [[-1]], "L": [[0]], "W": [[1]], "C": [[1]]}], "couplings": []}))
64
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import time
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from fractions import Fraction
from typing import Any, TypeGuard

import flint
from flint import arb_mat, fmpq, fmpq_mat, fmpq_poly, fmpz_poly

__all__ = ["AuditInputError", "AuditResult", "audit", "system_sha256"]

SYSTEM_FORMAT = "retro-lmi/system@1"
CERTIFICATE_FORMAT = "retro-lmi/certificate@1"
_NAMES = ("A", "L", "W", "C", "B", "Z", "U", "E", "D")
_EXACT_MAX = 60  # largest matrix whose definiteness is decided by exact elimination
_EXIT = {"valid": 0, "invalid": 1, "undecided": 3}


class AuditInputError(ValueError):
    """An unreadable file, not JSON, or a document of the wrong format (one line)."""


class _OverBudget(Exception):
    pass


class _Invalid(Exception):
    """Raised inside a part's check: the evidence does not prove the claim."""


class _Undecided(Exception):
    """Raised inside a part's check: the audit cannot tell."""


@dataclass(frozen=True)
class AuditResult:
    """The audit's answer: ``status`` valid (exit 0), invalid (1) or undecided (3)."""

    status: str
    exit_code: int
    reason: str
    verdict: str | None
    parts: list[dict[str, Any]] = field(default_factory=list)
    system_sha256: str = ""
    seconds: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict of every field."""
        return asdict(self)


# ----------------------------------------------------------------- reading the system

def _load(obj: Any, what: str, fmt: str) -> dict[str, Any]:
    if isinstance(obj, str | os.PathLike):
        what = f"{what} {os.fspath(obj)}"
        try:
            with open(obj, encoding="utf-8") as fh:
                obj = json.load(fh)
        except OSError as exc:
            raise AuditInputError(f"{what}: cannot read ({exc.strerror})") from None
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise AuditInputError(f"{what}: not JSON ({exc})") from None
    if not isinstance(obj, Mapping):
        raise AuditInputError(f"{what}: expected a JSON object, found {type(obj).__name__}")
    if obj.get("format") != fmt:
        raise AuditInputError(f"{what}: format {obj.get('format')!r}, expected {fmt!r}")
    return dict(obj)


def _rows(value: Any, where: str) -> list[list[float]]:
    """A list of rows of finite numbers, as floats (rectangular)."""
    if not isinstance(value, list) or any(not isinstance(r, list) for r in value):
        raise AuditInputError(f"{where}: expected a matrix (a list of rows)")
    out = []
    for row in value:
        if any(isinstance(x, bool) or not isinstance(x, int | float) for x in row):
            raise AuditInputError(f"{where}: an entry is not a number")
        try:
            frow = [float(x) for x in row]
        except OverflowError:
            raise AuditInputError(f"{where}: an entry is not finite") from None
        if not all(map(math.isfinite, frow)):
            raise AuditInputError(f"{where}: an entry is not finite")
        out.append(frow)
    if len({len(r) for r in out}) > 1:
        raise AuditInputError(f"{where}: rows of different lengths")
    return out


def _ncols(rows: list[list[float]]) -> int:
    return len(rows[0]) if rows else 0


#: The top-level keys of a system file (any other is refused, as the package's reader does).
_TOP_LEVEL = ("format", "name", "meta", "dt", "subsystems", "couplings")


def _canonical(system: Mapping[str, Any]) -> dict[str, Any]:
    """The canonical content of a ``retro-lmi/system@1`` dict (spec, steps 1-2)."""
    subs, ids = [], []
    raw = system.get("subsystems")
    if not isinstance(raw, list) or not raw:
        raise AuditInputError("system: 'subsystems' must be a non-empty list")
    for k, item in enumerate(raw):
        sid = item.get("id") if isinstance(item, Mapping) else None
        if not isinstance(sid, str) or not sid or sid in ids:
            raise AuditInputError(f"system: subsystems[{k}] has a missing or repeated id")
        given = {key: _rows(item[key], f"system: subsystem {sid!r}, {key}")
                 for key in _NAMES if item.get(key) not in (None, [])}
        if "A" not in given:
            raise AuditInputError(f"system: subsystem {sid!r} has no A")
        n = len(given["A"])
        cols = {key: len(m[0]) for key, m in given.items()}
        p, q, l_ = cols.get("L", 0), len(given.get("W", [])), len(given.get("C", []))
        m = next((cols[key] for key in ("B", "U", "D") if key in given), 0)
        shapes = {"A": (n, n), "L": (n, p), "W": (q, n), "C": (l_, n), "B": (n, m),
                  "Z": (q, p), "U": (q, m), "E": (l_, p), "D": (l_, m)}
        entry: dict[str, Any] = {"id": sid}
        for key, (r, c) in shapes.items():
            mat = given.get(key, [[0.0] * c for _ in range(r)])
            if len(mat) != r or any(len(row) != c for row in mat):
                raise AuditInputError(f"system: subsystem {sid!r}, {key}: expected {r}x{c}")
            entry[key] = mat
        subs.append(entry)
        ids.append(sid)
    shape = {s["id"]: (_ncols(s["L"]), len(s["W"])) for s in subs}
    cpl = []
    raw_c = system.get("couplings", [])
    for cp in raw_c if isinstance(raw_c, list) else [None]:
        if not isinstance(cp, Mapping) or cp.get("to") not in shape or cp.get("from") not in shape:
            raise AuditInputError("system: a coupling is not {to, from, M} with known ids")
        M = _rows(cp.get("M"), f"system: coupling to {cp['to']!r} from {cp['from']!r}")
        r, cc = shape[cp["to"]][0], shape[cp["from"]][1]
        M = M or [[] for _ in range(r if cc == 0 else 0)]  # [] for an r x 0 or 0 x c M
        if len(M) != r or any(len(row) != cc for row in M):
            raise AuditInputError(f"system: coupling to {cp['to']!r} from {cp['from']!r}: "
                                  f"expected {r}x{cc}")
        cpl.append({"to": cp["to"], "from": cp["from"], "M": M})
    cpl.sort(key=lambda c: (c["to"], c["from"]))
    if len({(c["to"], c["from"]) for c in cpl}) != len(cpl):
        raise AuditInputError("system: a coupling is given twice")
    unknown = sorted(str(k) for k in system if k not in _TOP_LEVEL)
    if unknown:   # a misspelt "dt" must not make a discrete system continuous
        raise AuditInputError(f"system: unknown top-level key(s) {', '.join(unknown)}")
    dt = system.get("dt")
    if dt is not None and (isinstance(dt, bool) or not isinstance(dt, int | float)
                           or not (math.isfinite(dt) and dt > 0)):
        raise AuditInputError("system: 'dt' must be null or a sampling period > 0")
    return {"format": SYSTEM_FORMAT, "dt": None if dt is None else float(dt),
            "subsystems": subs, "couplings": cpl}


def _no_negative_zero(obj: Any) -> Any:
    """The canonical content writes every ``-0.0`` as ``0.0`` (``x + 0.0``)."""
    if isinstance(obj, float):
        return obj + 0.0
    if isinstance(obj, list):
        return [_no_negative_zero(x) for x in obj]
    if isinstance(obj, dict):
        return {k: _no_negative_zero(v) for k, v in obj.items()}
    return obj


def system_sha256(system: Mapping[str, Any]) -> str:
    """SHA-256 (hex) of a system's canonical content (docs/pages/certificates.md).

    Parameters
    ----------
    system : mapping
        A parsed ``retro-lmi/system@1`` document.

    Returns
    -------
    str
        64 lowercase hexadecimal digits.
    """
    text = json.dumps(_no_negative_zero(_canonical(system)), sort_keys=True,
                      separators=(",", ":"), ensure_ascii=True, allow_nan=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


# ------------------------------------------------------------------ exact matrices

def _q(x: float) -> fmpq:
    return fmpq(*Fraction(x).as_integer_ratio())


def _mat(rows: list[list[float]], r: int, c: int) -> fmpq_mat:
    return fmpq_mat(r, c, [_q(x) for row in rows for x in row])


def _eye(k: int) -> fmpq_mat:
    return fmpq_mat(k, k, [int(i == j) for i in range(k) for j in range(k)])


def _blocks(blocks: dict[tuple[int, int], fmpq_mat], rs: list[int], cs: list[int]) -> fmpq_mat:
    """The matrix with row/column block sizes ``rs``/``cs`` and the given blocks."""
    ro, co = [sum(rs[:k]) for k in range(len(rs))], [sum(cs[:k]) for k in range(len(cs))]
    width = sum(cs)
    flat: list[Any] = [0] * (sum(rs) * width)
    for (i, j), b in blocks.items():
        e, w = b.entries(), b.ncols()
        for r in range(b.nrows()):
            start = (ro[i] + r) * width + co[j]
            flat[start:start + w] = e[r * w:(r + 1) * w]
    return fmpq_mat(sum(rs), width, flat)


class _Net:
    """The system's matrices as exact rationals and its coupling graph."""

    def __init__(self, canon: dict[str, Any]) -> None:
        self.ids = [s["id"] for s in canon["subsystems"]]
        self.dt = canon["dt"]
        self.sub: dict[str, dict[str, Any]] = {}
        for s in canon["subsystems"]:
            n, p, q = len(s["A"]), _ncols(s["L"]), len(s["W"])
            ll = len(s["C"])
            self.sub[s["id"]] = {"n": n, "p": p, "q": q, "l": ll, "A": _mat(s["A"], n, n),
                                 "L": _mat(s["L"], n, p), "W": _mat(s["W"], q, n),
                                 "Z": _mat(s["Z"], q, p), "C": _mat(s["C"], ll, n)}
        self.M = {}
        self.into: dict[str, list[tuple[str, fmpq_mat]]] = {i: [] for i in self.ids}
        self.succ: dict[str, set[str]] = {i: set() for i in self.ids}
        self.pred: dict[str, set[str]] = {i: set() for i in self.ids}
        for c in canon["couplings"]:
            to, frm = c["to"], c["from"]
            self.M[(to, frm)] = _mat(c["M"], self.sub[to]["p"], self.sub[frm]["q"])
            self.into[to].append((frm, self.M[(to, frm)]))
            if any(x != 0 for row in c["M"] for x in row):
                self.succ[frm].add(to)
                self.pred[to].add(frm)

    def diag(self, key: str, J: list[str]) -> fmpq_mat:
        d = {"A": ("n", "n"), "L": ("n", "p"), "W": ("q", "n"), "Z": ("q", "p")}[key]
        return _blocks({(k, k): self.sub[i][key] for k, i in enumerate(J)},
                       [self.sub[i][d[0]] for i in J], [self.sub[i][d[1]] for i in J])

    def coupling(self, J: list[str]) -> fmpq_mat:
        """``M_II`` (rows: the v_i, columns: the w_j, of the members of J)."""
        pos = {i: k for k, i in enumerate(J)}
        blocks = {(pos[t], pos[f]): M for t in J for f, M in self.into[t] if f in pos}
        return _blocks(blocks, [self.sub[i]["p"] for i in J], [self.sub[i]["q"] for i in J])

    def imz(self, J: list[str], M: fmpq_mat | None = None) -> fmpq_mat:
        """``I - Z_J M_JJ``."""
        ZM = self.diag("Z", J) * (self.coupling(J) if M is None else M)
        return _eye(ZM.nrows()) - ZM

    def closed(self, J: list[str]) -> tuple[fmpq, fmpq_mat | None]:
        """``det(I - Z_J M_JJ)`` and, when nonzero,
        ``A_cl(J) = A_J + L_J M_JJ (I - Z_J M_JJ)^{-1} W_J``."""
        M, W = self.coupling(J), self.diag("W", J)
        imz = self.imz(J, M)
        det = imz.det()
        if det == 0:
            return det, None
        X = imz.solve(W) if W.nrows() and any(self.sub[i]["Z"].entries() for i in J) else W
        return det, self.diag("A", J) + self.diag("L", J) * M * X


# ------------------------------------------------------------- exact decisions

@contextmanager
def _prec(bits: int) -> Iterator[None]:
    old = flint.ctx.prec
    flint.ctx.prec = bits
    try:
        yield
    finally:
        flint.ctx.prec = old


def _routh(a: list[Any]) -> bool | None:
    """Routh's test of p(s) = sum a[i] s^(k-i), a[0] > 0, on exact (fmpq) or ball (arb)
    coefficients: True if every first-column entry is > 0, False if one is <= 0, None if a
    ball cannot tell. The first column is a_0, D_1, D_2/D_1, ..., D_k/D_(k-1), D_m the
    Hurwitz determinants: all D_m > 0 (p strictly Hurwitz) iff every entry is > 0."""
    r0, r1 = a[0::2], a[1::2]
    for _ in range(len(a) - 1):  # rows 1 .. k of the array; a[0] = 1 > 0
        x = r1[0]
        if not x > 0:
            return False if x <= 0 else None
        r0, r1 = r1, [r0[j + 1] - r0[0] * (r1[j + 1] if j + 1 < len(r1) else 0) / x
                      for j in range(len(r0) - 1)]
    return True


def _hurwitz(B: fmpq_mat) -> bool:
    """Exactly: every eigenvalue of B has real part < 0. Routh's test on the exact
    characteristic polynomial, run on balls first (fast) and exactly where they overlap 0."""
    if B.nrows() == 0:
        return True
    a = B.charpoly().coeffs()[::-1]  # monic, highest power first
    for bits in (128, 512):
        with _prec(bits):
            res = _routh([flint.arb(x) for x in a])
        if res is not None:
            return res
    return bool(_routh(a))


def _shift(A: fmpq_mat, c: fmpq) -> fmpq_mat:
    return A + _eye(A.nrows()) * c


def _schur(A: fmpq_mat, c: fmpq) -> bool:
    """Exactly: every eigenvalue of A has modulus < 1 - c (discrete-time stability
    against the contraction margin c). The disc |z| < r = 1 - c is mapped onto the open
    left half plane by z = r (1 + s) / (1 - s); q(s) = (1 - s)^n p(r (1 + s)/(1 - s)),
    p(z) = det(z I - A), has the images of the eigenvalues as roots; its s^n coefficient
    is (-1)^n p(-r) (zero: -r is an eigenvalue, on the circle). Then Routh's test."""
    n = A.nrows()
    if n == 0:
        return True
    r = fmpq(1) - c
    if r <= 0:
        return False
    p = A.charpoly().coeffs()          # ascending
    q = fmpq_poly([0])
    rk = fmpq(1)
    for k in range(n + 1):
        q += p[k] * rk * fmpq_poly([1, 1]) ** k * fmpq_poly([1, -1]) ** (n - k)
        rk *= r
    if q.degree() < n:
        return False
    a = q.coeffs()[::-1]               # highest power first
    if a[0] < 0:
        a = [-x for x in a]
    return bool(_routh([x / a[0] for x in a]))


def _stable(A: fmpq_mat, c: fmpq, discrete: bool = False) -> bool:
    """Abscissa of A < -c, exactly (``discrete``: spectral radius < 1 - c)."""
    if discrete:
        return _schur(A, c)
    return _hurwitz(_shift(A, c))


def _at_most(A: fmpq_mat, c: fmpq, discrete: bool) -> bool | None:
    """Growth of A <= -c (abscissa, or in discrete time rho - 1), exactly, ties allowed
    (:func:`_abscissa_at_most`, :func:`_radius_at_most`)."""
    if not discrete:
        return _abscissa_at_most(A, c)
    return _radius_at_most(A, c)


def _radius_at_most(A: fmpq_mat, c: fmpq) -> bool | None:
    """Spectral radius of A <= 1 - c, exactly (ties on the circle allowed); None when the
    root isolation cannot tell.

    With ``B = A / (1 - c)``, per irreducible factor f of the characteristic polynomial
    of B: isolated root balls inside the unit disc prove it, one outside disproves it. A
    root on the unit circle, ``lambda``, has ``conj(lambda) = 1 / lambda`` as a root too,
    so f is self-reciprocal: ``f = z -+ 1`` (roots +-1, on the circle) or palindromic of
    even degree ``2m``, ``f(z) = z^m g(z + 1/z)``, whose roots all lie on the circle iff
    those of g are real in ``[-2, 2]`` (``z + 1/z = 2 cos(theta)``); otherwise its roots
    off the circle come in pairs ``lambda, 1/lambda`` and one is outside."""
    if _schur(A, c):
        return True
    r = fmpq(1) - c
    if r <= 0:
        return None
    num = (A * (fmpq(1) / r)).charpoly().numer()
    for f, _ in num.factor()[1]:
        cs = [int(x) for x in f.coeffs()]    # ascending
        if len(cs) == 2 and abs(cs[0]) == abs(cs[1]):
            continue                           # z -+ 1: a root on the circle
        g = _palindromic_part(cs)
        for bits in (53, 212, 848):
            with _prec(bits):
                roots: list[Any] = [z[0] for z in f.complex_roots()]  # type: ignore[index]
                if all(abs(z).upper() < 1 for z in roots):
                    break
                if any(abs(z).lower() > 1 for z in roots):
                    return False
                if g is not None:
                    xs: list[Any] = [x[0] for x in g.complex_roots()]  # type: ignore[index]
                    if any(not (x.imag == 0 and x.imag.is_exact()) or abs(x.real).lower() > 2
                           for x in xs):
                        return False
                    if all(abs(x.real).upper() < 2 for x in xs):
                        break                  # every root of f on the circle
        else:
            return None
    return True


def _palindromic_part(cs: list[int]) -> fmpz_poly | None:
    """For a palindromic ``f`` of even degree ``2m`` (ascending coefficients ``cs``), the
    ``g`` of degree ``m`` with ``f(z) = z^m g(z + 1/z)``; None for any other ``f``.
    ``z^j + z^-j = D_j(z + 1/z)`` with ``D_0 = 2``, ``D_1 = x``,
    ``D_(j+1) = x D_j - D_(j-1)``."""
    d = len(cs) - 1
    if d % 2 or d == 0 or cs != cs[::-1]:
        return None
    m = d // 2
    x = fmpz_poly([0, 1])
    D = [fmpz_poly([2]), x]
    while len(D) <= m:
        D.append(x * D[-1] - D[-2])
    g = fmpz_poly([cs[m]])
    for j in range(1, m + 1):
        g += cs[m + j] * D[j]
    return g


def _abscissa_at_most(A: fmpq_mat, c: fmpq) -> bool | None:
    """Abscissa of A <= -c, exactly (ties allowed); None when the root isolation cannot tell.

    Per irreducible factor f of the characteristic polynomial of A + cI: isolated root
    balls left of 0 prove it, one right of 0 disproves it. A root on the imaginary axis,
    i*w, is shared by f and f(-s) (conjugates), so f(-s) = +-f(s): f is odd (then f = s)
    or even, f(s) = h(s^2), whose roots all lie on the axis iff those of h are real < 0.
    """
    if _stable(A, c):
        return True
    num = _shift(A, c).charpoly().numer()
    for f, _ in num.factor()[1]:
        cs = [int(x) for x in f.coeffs()]
        even = all(x == 0 for x in cs[1::2])
        if all(x == 0 for x in cs[0::2]):  # odd and irreducible: f = s, root 0
            continue
        for bits in (53, 212, 848):
            with _prec(bits):
                roots: list[Any] = [r[0] for r in f.complex_roots()]  # type: ignore[index]
                if all(r.real.upper() < 0 for r in roots):
                    break
                if any(r.real.lower() > 0 for r in roots):
                    return False
                if even:
                    hr: list[Any] = [h[0] for h in fmpz_poly(cs[0::2]).complex_roots()]  # type: ignore[index]
                    if any(not (h.imag == 0 and h.imag.is_exact()) or h.real.lower() > 0
                           for h in hr):
                        return False
                    if all(h.real.upper() < 0 for h in hr):
                        break
        else:
            return None
    return True


def _exact_pd(S: fmpq_mat) -> bool:
    """Sylvester: every leading principal minor > 0. A fraction-free LU (Bareiss) that needs
    no row exchange has them on the diagonal of U; an exchange means a zero leading minor."""
    Z, _ = S.numer_denom()  # S times a positive integer: the same inertia
    P, _, _, U = Z.fflu()
    return bool(P.is_one()) and all(U[k, k] > 0 for k in range(S.nrows()))


def _pd(S: fmpq_mat) -> bool | None:
    """S (exact, symmetric) positive definite? True, False, or None (cannot tell).

    Fast path, proof: with any square X, T = X S X^T. If every Gershgorin disc of T lies in
    (0, inf) (T_ii - sum_{j != i} |T_ij| > 0, decided on balls enclosing the exact T), the
    symmetric T has positive eigenvalues, so T is nonsingular, hence X is, and
    y^T S y = z^T T z > 0 with z = X^{-T} y != 0 for every y != 0: S > 0. X is the inverse of
    a float Cholesky factor of S (T is then close to I), an exact matrix of binary floats;
    nothing about X needs to be proved. When the float factorisation breaks down at pivot j,
    v = [-R_1^{-T} r; 1; 0] (v^T S v = pivot in exact arithmetic) is tested on balls:
    v^T S v <= 0 disproves. The exact test decides what is left, up to _EXACT_MAX.
    """
    k = S.nrows()
    if k == 0:
        return True
    if k <= 8:
        return _exact_pd(S)
    with _prec(128):
        Sa = arb_mat(S)
        F = [[float(x) for x in row] for row in Sa.mid().tolist()]
        R: list[list[float]] = []
        for i in range(k):
            row = [0.0] * k
            for j in range(i):
                row[j] = (F[i][j] - sum(map(float.__mul__, row[:j], R[j][:j]))) / R[j][j]
            d = F[i][i] - sum(x * x for x in row[:i])
            if not d > 0:
                y = [0.0] * i + [1.0] + [0.0] * (k - i - 1)
                for j in reversed(range(i)):  # R_1^T y = -r
                    y[j] = -(row[j] + math.fsum(R[t][j] * y[t] for t in range(j + 1, i))) / R[j][j]
                v = arb_mat(k, 1, y)
                if (v.transpose() * Sa * v)[0, 0].upper() <= 0:
                    return False
                break
            row[i] = math.sqrt(d)
            R.append(row)
        else:
            X = arb_mat(R).solve(arb_mat(_eye(k)), algorithm="approx").mid()
            T = (X * Sa * X.transpose()).tolist()
            if all(T[i][i] - sum((abs(x) for j, x in enumerate(T[i]) if j != i), flint.arb(0)) > 0
                   for i in range(k)):
                return True
    return _exact_pd(S) if k <= _EXACT_MAX else None


def _psd(S: fmpq_mat) -> bool:
    """S (exact, symmetric) positive semidefinite: symmetric elimination, where a zero pivot
    needs a zero row ([[0, b], [b, c]] with b != 0 is indefinite)."""
    k = S.nrows()
    a = [[S[i, j] for j in range(k)] for i in range(k)]
    for p in range(k):
        d = a[p][p]
        if d < 0 or (d == 0 and any(a[p][j] != 0 for j in range(p + 1, k))):
            return False
        if d != 0:
            for i in range(p + 1, k):
                f = a[i][p] / d
                for j in range(p + 1, k):
                    a[i][j] -= f * a[p][j]
    return True


def _definite(S: fmpq_mat, what: str, sign: int = 1) -> None:
    """Raise _Invalid when sign*S is not positive definite, _Undecided when it cannot tell."""
    res = _pd(S * sign)
    if res is False:
        raise _Invalid(f"{what} is not {'positive' if sign > 0 else 'negative'} definite")
    if res is None:
        raise _Undecided(f"cannot decide whether {what} is definite (too large for the "
                         "exact test, too ill-conditioned for the ball test)")


# -------------------------------------------------------------------------- graph

def _sccs(net: _Net) -> set[frozenset[str]]:
    import networkx as nx

    g = nx.DiGraph()
    g.add_nodes_from(net.ids)
    g.add_edges_from((f, t) for f in net.ids for t in net.succ[f])
    return {frozenset(c) for c in nx.strongly_connected_components(g)}


def _strong(J: frozenset[str], net: _Net) -> bool:
    """G[J] strongly connected: everything reached from one node forwards and backwards."""
    for adj in (net.succ, net.pred):
        start = next(iter(J))
        seen, todo = {start}, [start]
        while todo:
            for u in adj[todo.pop()] & J - seen:
                seen.add(u)
                todo.append(u)
        if seen != J:
            return False
    return True


def _sc_subsets(part: list[str], net: _Net, clock: _Clock) -> Iterator[frozenset[str]]:
    """The strongly connected induced subsets of ``part``: the weakly connected ones, each
    once (Wernicke's ESU: v the least member, growth only by exclusive neighbours > v),
    kept when strongly connected."""
    rank = {v: k for k, v in enumerate(part)}
    nbr = {v: (net.succ[v] | net.pred[v]) & set(part) for v in part}

    def grow(sub: frozenset[str], ext: set[str], closed: set[str], v: str
             ) -> Iterator[frozenset[str]]:
        clock.check("enumerating the part's strongly connected subsets")
        if _strong(sub, net):
            yield sub
        ext = set(ext)
        while ext:
            w = ext.pop()
            new = ext | {u for u in nbr[w] if u not in closed and rank[u] > rank[v]}
            yield from grow(sub | {w}, new, closed | nbr[w], v)

    for v in part:
        yield from grow(frozenset([v]), {u for u in nbr[v] if rank[u] > rank[v]},
                        nbr[v] | {v}, v)


class _Clock:
    def __init__(self, budget: float | None) -> None:
        self.start = time.monotonic()
        self.end = math.inf if budget is None else self.start + budget
        self.budget = budget

    def check(self, what: str) -> None:
        if time.monotonic() > self.end:
            raise _OverBudget(f"budget of {self.budget:g} s exceeded while {what}")


# ---------------------------------------------------------------------- evidence

def _number(x: Any, what: str) -> fmpq:
    if isinstance(x, bool) or not isinstance(x, int | float) or not math.isfinite(x):
        raise _Invalid(f"{what} is not a finite number: {x!r}")
    return _q(float(x))


def _block_of(ev: Mapping[str, Any], key: str, i: str, r: int, c: int, sym: bool) -> fmpq_mat:
    d = ev.get(key)
    if not isinstance(d, Mapping) or i not in d:
        raise _Invalid(f"evidence has no {key} block for {i!r}")
    try:
        rows = _rows(d[i], f"{key}[{i!r}]")
    except AuditInputError as exc:
        raise _Invalid(str(exc)) from None
    if len(rows) != r or any(len(row) != c for row in rows):
        raise _Invalid(f"{key}[{i!r}] is not {r}x{c}")
    m = _mat(rows, r, c)
    if sym and m != m.transpose():
        raise _Invalid(f"{key}[{i!r}] is not symmetric")
    return m


def _enumeration(net: _Net, part: list[str], ev: Mapping[str, Any], margin: fmpq,
                 cm: fmpq | None, clock: _Clock) -> str:
    listed, blocks = [], ev.get("blocks")
    if not isinstance(blocks, list):
        raise _Invalid("enumeration evidence without a list of blocks")
    for b in blocks:
        s = b.get("subsystems") if isinstance(b, Mapping) else None
        if not _ids(s) or not set(s) <= set(part):
            raise _Invalid(f"block {s!r} is not a list of members of the part")
        listed.append(frozenset(s))
    want = set(_sc_subsets(part, net, clock))
    if len(set(listed)) != len(listed):
        raise _Invalid("a block is listed twice")
    if missing := want - set(listed):
        raise _Invalid(f"enumeration misses the strongly connected block "
                       f"{_name(min(missing, key=sorted))} ({len(missing)} missing)")
    if extra := set(listed) - want:
        raise _Invalid(f"block {_name(min(extra, key=sorted))} is not a strongly connected "
                       "induced subset")
    order = {i: k for k, i in enumerate(net.ids)}
    for B in listed:
        J = sorted(B, key=order.__getitem__)
        clock.check(f"checking block {_name(J)}")
        _, A = net.closed(J)
        if A is None:
            raise _Invalid(f"block {_name(J)} is ill-posed: det(I - Z M) = 0")
        disc = net.dt is not None
        if cm is not None and cm > margin and _stable(A, cm, disc):
            continue  # stable against cm, so against the margin too
        if not _stable(A, margin, disc):
            raise _Invalid(f"block {_name(J)} is not stable: an eigenvalue of "
                           + (f"A_cl has modulus >= 1 - {float(margin)!r}" if disc else
                              f"A_cl has real part >= -{float(margin)!r}"))
        if cm is not None and cm > margin:
            ok = _at_most(A, cm, disc)
            if not ok:
                msg = (f"block {_name(J)}: abscissa <= -certified_margin "
                       f"{float(cm)!r}")
                raise _Invalid(msg + " is false") if ok is False else _Undecided(msg + " open")
    return f"{len(listed)} strongly connected blocks, each well-posed and stable (exact)"


def _decay_without_loops(net: _Net, part: list[str], ev: Mapping[str, Any], margin: fmpq,
                         kind: str) -> fmpq:
    """The evidence's decay ``a >= margin``, on a part with every ``Z_i = 0``."""
    a = _number(ev.get("decay"), "decay")
    if a < margin:
        raise _Invalid(f"decay {float(a)!r} < margin {float(margin)!r}")
    for i in part:
        if any(x != 0 for x in net.sub[i]["Z"].entries()):
            raise _Invalid(f"{kind} evidence needs Z = 0; {i!r} has Z != 0")
    return a


def _diagonal_P(net: _Net, part: list[str], ev: Mapping[str, Any], clock: _Clock
                ) -> tuple[fmpq_mat, fmpq_mat]:
    """``P = blkdiag(P_i)`` of the evidence, each ``P_i > 0`` checked exactly, and the
    part's closed loop ``A_cl = A + L M W`` (no algebraic loops)."""
    Ps = {}
    for i in part:
        n = net.sub[i]["n"]
        Ps[i] = _block_of(ev, "P", i, n, n, True)
        clock.check(f"checking P[{i!r}]")
        _definite(Ps[i], f"P[{i!r}]")
    A = net.diag("A", part) + net.diag("L", part) * net.coupling(part) * net.diag("W", part)
    sizes = [net.sub[i]["n"] for i in part]
    return _blocks({(k, k): Ps[i] for k, i in enumerate(part)}, sizes, sizes), A


def _lyapunov(net: _Net, part: list[str], ev: Mapping[str, Any], margin: fmpq,
              clock: _Clock) -> str:
    a = _decay_without_loops(net, part, ev, margin, "lyapunov")
    P, A = _diagonal_P(net, part, ev, clock)
    Ap = _shift(A, a)
    clock.check("checking the Lyapunov inequality")
    _definite(Ap.transpose() * P + P * Ap, "(A + aI)^T P + P (A + aI)", -1)
    return (f"P > 0 and (A + aI)^T P + P (A + aI) < 0 with a = {float(a)!r} on "
            f"{A.nrows()} states")


def _stein(net: _Net, part: list[str], ev: Mapping[str, Any], margin: fmpq,
           clock: _Clock) -> str:
    """Discrete time: P = blkdiag(P_i) > 0 and P - Ad^T P Ad > 0, Ad = A_cl / (1 - a),
    a >= margin, Z = 0 on the part. For every subset S (a principal block submatrix of
    A_cl) the rows outside S only add positive semidefinite terms to (Ad^T P Ad)_SS, so
    the Stein inequality holds on S and rho(A_cl(S)) < 1 - a <= 1 - margin."""
    a = _decay_without_loops(net, part, ev, margin, "stein")
    if not a < 1:
        raise _Invalid(f"decay {float(a)!r} >= 1: no contraction margin")
    P, A = _diagonal_P(net, part, ev, clock)
    Ad = A * (fmpq(1) / (fmpq(1) - a))
    clock.check("checking the Stein inequality")
    _definite(P - Ad.transpose() * P * Ad, "P - Ad^T P Ad")
    return (f"P > 0 and P - Ad^T P Ad > 0, Ad = A_cl / (1 - a), a = {float(a)!r}, on "
            f"{A.nrows()} states")


def _take(entries: list[Any], width: int, rows: list[int], cols: list[int]) -> fmpq_mat:
    """The submatrix on ``rows`` x ``cols`` of the matrix with these row-major entries."""
    return fmpq_mat(len(rows), len(cols), [entries[r * width + c] for r in rows for c in cols])


def _square(ev: Mapping[str, Any], key: str, k: int, what: str) -> fmpq_mat:
    """The exactly symmetric ``k x k`` matrix ``ev[key]`` (``[]`` when ``k == 0``)."""
    try:
        rows = _rows(ev.get(key), what)
    except AuditInputError as exc:
        raise _Invalid(str(exc)) from None
    if k == 0 and rows == []:
        return fmpq_mat(0, 0)
    if len(rows) != k or any(len(row) != k for row in rows):
        raise _Invalid(f"{what} is not {k}x{k}")
    m = _mat(rows, k, k)
    if m != m.transpose():
        raise _Invalid(f"{what} is not symmetric")
    return m


def _pattern_layout(net: _Net, part: list[str], ev: Mapping[str, Any]
                    ) -> tuple[list[list[str]], list[set[str]], list[str], list[list[str]]]:
    """The clusters ``H_m`` (part order), ``N_m``, ``F`` and ``d_m``, recomputed from the
    clusters, the radius and the coupling graph; the structural conditions checked."""
    radius = ev.get("radius")
    if isinstance(radius, bool) or radius not in (0, 1):
        raise _Invalid(f"radius {radius!r} is not 0 or 1")
    raw = ev.get("clusters")
    if not isinstance(raw, list) or not raw:
        raise _Invalid("pattern evidence without a list of clusters")
    inpart, rank = set(part), {i: k for k, i in enumerate(part)}
    nbr = {i: (net.succ[i] | net.pred[i]) & inpart - {i} for i in part}
    H: list[list[str]] = []
    seen: set[str] = set()
    for c in raw:
        s = c.get("subsystems") if isinstance(c, Mapping) else None
        if not _ids(s) or len(set(s)) != len(s) or not set(s) <= inpart:
            raise _Invalid(f"cluster {s!r} is not a list of distinct members of the part")
        if set(s) & seen:
            raise _Invalid(f"clusters overlap at {_name(set(s) & seen)}")
        seen |= set(s)
        H.append(sorted(s, key=rank.__getitem__))
    near = [set(h).union(*(nbr[k] for k in h)) if radius else set(h) for h in H]
    for m1 in range(len(near)):
        for m2 in range(m1 + 1, len(near)):
            if near[m1] & near[m2]:
                raise _Invalid(f"the near regions of clusters {_name(H[m1])} and "
                               f"{_name(H[m2])} overlap")
            if any(nbr[k] & near[m2] for k in near[m1]):
                raise _Invalid(f"the near regions of clusters {_name(H[m1])} and "
                               f"{_name(H[m2])} are adjacent")
    allnear = set().union(*near)
    far = [i for i in part if i not in allnear]
    inter = [[f for f in far if nbr[f] & Nm] for Nm in near]
    return H, near, far, inter


def _pattern(net: _Net, part: list[str], ev: Mapping[str, Any], margin: fmpq,
             clock: _Clock) -> str:
    """Base cone and every pattern cone negative definite (docs/pages/certificates.md)."""
    a = _decay_without_loops(net, part, ev, margin, "pattern")
    H, near, far, inter = _pattern_layout(net, part, ev)
    size = {i: net.sub[i]["n"] for i in part}
    start, o = {}, 0
    for i in part:
        start[i], o = o, o + size[i]

    def states(J: list[str]) -> list[int]:
        return [start[i] + t for i in J for t in range(size[i])]

    def blockdiag(mats: list[fmpq_mat]) -> fmpq_mat:
        ks = [m.nrows() for m in mats]
        return _blocks({(k, k): m for k, m in enumerate(mats)}, ks, ks)

    def cone(Au: fmpq_mat, P: fmpq_mat) -> fmpq_mat:
        return Au.transpose() * P + P * Au

    Pfar = ev.get("P_far")
    if not isinstance(Pfar, Mapping) or set(Pfar) != set(far):
        raise _Invalid(f"P_far must give a block for exactly the far subsystems "
                       f"{_name(far)}")
    PF = {}
    for f in far:
        PF[f] = _block_of(ev, "P_far", f, size[f], size[f], True)
        clock.check(f"checking P_far[{f!r}]")
        _definite(PF[f], f"P_far[{f!r}]")
    D = [_square(c, "D", len(states(d)), f"D of cluster {_name(h)}")
         for c, h, d in zip(ev["clusters"], H, inter, strict=True)]
    A = net.diag("A", part) + net.diag("L", part) * net.coupling(part) * net.diag("W", part)
    Ap = _shift(A, a)
    ent, width = Ap.entries(), Ap.ncols()
    cones = 0
    if far:
        fs = states(far)
        X = cone(_take(ent, width, fs, fs), blockdiag([PF[f] for f in far]))
        pos = {s_: k for k, s_ in enumerate(fs)}
        for d, Dm in zip(inter, D, strict=True):
            ix = [pos[s_] for s_ in states(d)]
            for r, rr in enumerate(ix):
                for c, cc in enumerate(ix):
                    X[rr, cc] += Dm[r, c]
        clock.check("checking the base cone")
        _definite(X, "the base cone X_FF(P_F) + sum_m E^T D_m E", -1)
        cones += 1
    for c, h, Nm, d, Dm in zip(ev["clusters"], H, near, inter, D, strict=True):
        pats = c.get("patterns")
        if not isinstance(pats, list) or len(pats) != 1 << len(h):
            raise _Invalid(f"cluster {_name(h)} must list all {1 << len(h)} patterns, "
                           f"found {len(pats) if isinstance(pats, list) else 0}")
        ring = [i for i in part if i in Nm and i not in set(h)]
        listed: set[frozenset[str]] = set()
        for pat in pats:
            sub = pat.get("subsystems") if isinstance(pat, Mapping) else None
            if not isinstance(sub, list) or not all(isinstance(i, str) for i in sub) or \
                    len(set(sub)) != len(sub) or not set(sub) <= set(h):
                raise _Invalid(f"pattern {sub!r} of cluster {_name(h)} is not a subset of it")
            if frozenset(sub) in listed:
                raise _Invalid(f"pattern {_name(sub)} of cluster {_name(h)} is listed twice")
            listed.add(frozenset(sub))
            Hp = [i for i in h if i in set(sub)]
            R = ring + Hp
            if not R and not d:
                continue  # an empty region and no interface: nothing to prove
            what = f"pattern {_name(Hp)} of cluster {_name(h)}"
            Pj = pat.get("P")
            if not isinstance(Pj, Mapping) or set(Pj) != set(ring):
                raise _Invalid(f"{what}: P must give a block for exactly {_name(ring)}")
            blocks = []
            for j in ring:
                blocks.append(_block_of(pat, "P", j, size[j], size[j], True))
                _definite(blocks[-1], f"{what}: P[{j!r}]")
            full = _square(pat, "full", len(states(Hp)), f"{what}: the full block")
            _definite(full, f"{what}: the full block")
            us, nR = states(R + d), len(states(R))
            Au = _take(ent, width, us, us)
            for r in range(nR, len(us)):
                for cc in range(nR, len(us)):
                    Au[r, cc] = 0  # the d-d block belongs to the base cone
            X = cone(Au, blockdiag([*blocks, full] + [PF[f] for f in d]))
            for r in range(Dm.nrows()):
                for cc in range(Dm.ncols()):
                    X[nR + r, nR + cc] -= Dm[r, cc]
            clock.check(f"checking {what}")
            _definite(X, f"the cone of {what}", -1)
            cones += 1
    return (f"{len(H)} clusters, base cone and {cones - bool(far)} pattern cones negative "
            f"definite with a = {float(a)!r} on {A.nrows()} states")


def _components(net: _Net, J: frozenset[str]) -> list[frozenset[str]]:
    """The strongly connected components of ``G[J]``."""
    import networkx as nx

    g = nx.DiGraph()
    g.add_nodes_from(J)
    g.add_edges_from((f, t) for f in J for t in net.succ[f] & J)
    return [frozenset(c) for c in nx.strongly_connected_components(g)]


def _prove_block(net: _Net, J: list[str], margin: fmpq, a: fmpq, clock: _Clock) -> None:
    """Sub-network J well-posed with abscissa < -margin and <= -a (exact)."""
    clock.check(f"checking block {_name(J)}")
    _, A = net.closed(J)
    if A is None:
        raise _Invalid(f"block {_name(J)} is ill-posed: det(I - Z M) = 0")
    if a > margin and _stable(A, a):
        return
    if not _stable(A, margin):
        raise _Invalid(f"block {_name(J)} is not stable: an eigenvalue of A_cl has real "
                       f"part >= -{float(margin)!r}")
    if a > margin:
        ok = _abscissa_at_most(A, a)
        if not ok:
            msg = f"block {_name(J)}: abscissa <= -{float(a)!r}"
            raise _Invalid(msg + " is false") if ok is False else _Undecided(msg + " open")


_NODE_FREE_MAX = 20  # an enumeration leaf has at most this many members outside F


def _node_sets(net: _Net, F: frozenset[str], S: frozenset[str], order: dict[str, int],
               clock: _Clock) -> set[frozenset[str]]:
    """Every strongly connected I with F <= I <= S."""
    if not F:
        return set(_sc_subsets(sorted(S, key=order.__getitem__), net, clock))
    free = sorted(S - F, key=order.__getitem__)
    if len(free) > _NODE_FREE_MAX:
        raise _Undecided(f"an enumeration leaf with {len(free)} free members (more than "
                         f"{_NODE_FREE_MAX}) is too large to enumerate")
    out = set()
    for mask in range(1 << len(free)):
        clock.check("enumerating an enumeration leaf")
        cand = F | {free[b] for b in range(len(free)) if mask >> b & 1}
        if _strong(cand, net):
            out.add(cand)
    return out


def _lyapunov_leaf(net: _Net, F: list[str], S: list[str], leaf: Mapping[str, Any],
                   a: fmpq, clock: _Clock) -> None:
    """P = blkdiag(full block on the states of F, P_j for j in S - F) > 0 and
    (A + bI)^T P + P (A + bI) < 0 with A = A_cl(S) (states: F first), b >= a."""
    b = _number(leaf.get("decay"), "leaf decay")
    if b < a:
        raise _Invalid(f"leaf decay {float(b)!r} < the tree's decay {float(a)!r}")
    for i in S:
        if any(x != 0 for x in net.sub[i]["Z"].entries()):
            raise _Invalid(f"a lyapunov leaf needs Z = 0; {i!r} has Z != 0")
    rest = [i for i in S if i not in set(F)]
    Pj = leaf.get("P")
    if not isinstance(Pj, Mapping) or set(Pj) != set(rest):
        raise _Invalid(f"a lyapunov leaf must give P for exactly {_name(rest)}")
    full = _square(leaf, "full", sum(net.sub[i]["n"] for i in F), "the full block on F")
    _definite(full, "the full block on F")
    blocks = [full]
    for j in rest:
        blocks.append(_block_of(leaf, "P", j, net.sub[j]["n"], net.sub[j]["n"], True))
        _definite(blocks[-1], f"P[{j!r}]")
    order = F + rest
    A = net.diag("A", order) + net.diag("L", order) * net.coupling(order) * \
        net.diag("W", order)
    Ap = _shift(A, b)
    ks = [m.nrows() for m in blocks]
    P = _blocks({(k, k): m for k, m in enumerate(blocks)}, ks, ks)
    clock.check("checking a lyapunov leaf")
    _definite(Ap.transpose() * P + P * Ap, "(A + aI)^T P + P (A + aI)", -1)


def _branch_and_bound(net: _Net, part: list[str], ev: Mapping[str, Any], margin: fmpq,
                      clock: _Clock) -> str:
    """Replay the recursion from the root (the part) and check every node it reaches."""
    a = _number(ev.get("decay"), "decay")
    if a < margin:
        raise _Invalid(f"decay {float(a)!r} < margin {float(margin)!r}")
    raw = ev.get("nodes")
    if not isinstance(raw, list):
        raise _Invalid("branch_and_bound evidence without a list of nodes")
    inpart = set(part)
    order = {i: k for k, i in enumerate(part)}
    nodes: dict[tuple[frozenset[str], frozenset[str]], Mapping[str, Any]] = {}
    for nd in raw:
        F = nd.get("F") if isinstance(nd, Mapping) else None
        S = nd.get("S") if isinstance(nd, Mapping) else None
        if not (isinstance(F, list) and all(isinstance(i, str) for i in F) and _ids(S)
                and set(F) <= set(S) <= inpart and len(set(F)) == len(F)
                and len(set(S)) == len(S)):
            raise _Invalid("a node is not {F, S} with F <= S distinct members of the part")
        key = (frozenset(F), frozenset(S))
        if key in nodes:
            raise _Invalid(f"node (F = {_name(F)}, S = {_name(S)}) is listed twice")
        nodes[key] = nd
    todo: list[tuple[frozenset[str], frozenset[str]]] = [(frozenset(), frozenset(part))]
    seen: set[tuple[frozenset[str], frozenset[str]]] = set()
    singles: set[str] = set()
    counts = {"split": 0, "enumeration": 0, "certificate": 0, "sets": 0}
    while todo:
        F, S = todo.pop()
        clock.check("replaying the branch and bound")
        comps = _components(net, S)
        if not F:
            if len(comps) > 1:
                for c in comps:
                    if len(c) == 1:
                        singles |= c
                    else:
                        todo.append((F, c))
                continue
        else:
            inside = next(c for c in comps if next(iter(F)) in c)
            if not F <= inside:
                continue  # no strongly connected I contains F
            S = inside
        if (F, S) in seen:
            continue
        seen.add((F, S))
        nd = nodes.get((F, S))
        where = f"node (F = {_name(F)}, S = {_name(S)})"
        if nd is None:
            raise _Invalid(f"{where} is reached by the recursion and has no record")
        if "split" in nd:
            k = nd["split"]
            if not isinstance(k, str) or k not in S - F:
                raise _Invalid(f"{where}: split {k!r} is not a member of S - F")
            todo += [(F, S - {k}), (F | {k}, S)]
            counts["split"] += 1
            continue
        leaf = nd.get("leaf")
        if not isinstance(leaf, Mapping):
            raise _Invalid(f"{where}: neither a split nor a leaf")
        kind = leaf.get("kind")
        Fl, Sl = sorted(F, key=order.__getitem__), sorted(S, key=order.__getitem__)
        try:
            if kind == "enumeration":
                listed = leaf.get("sets")
                if not isinstance(listed, list) or not all(_ids(c) for c in listed):
                    raise _Invalid("enumeration leaf without a list of sets")
                got = [frozenset(c) for c in listed]
                want = _node_sets(net, F, S, order, clock)
                if len(set(got)) != len(got) or set(got) != want:
                    raise _Invalid(f"the sets listed are not the {len(want)} strongly "
                                   "connected I with F <= I <= S")
                for c in got:
                    _prove_block(net, sorted(c, key=order.__getitem__), margin, a, clock)
                counts["enumeration"] += 1
                counts["sets"] += len(got)
            elif kind == "lyapunov":
                _lyapunov_leaf(net, Fl, Sl, leaf, a, clock)
                counts["certificate"] += 1
            elif kind in ("pattern", "dissipativity"):
                # every sub-network of S, with decay >= a (checked as the margin)
                (_pattern if kind == "pattern" else _dissipativity)(net, Sl, leaf, a, clock)
                counts["certificate"] += 1
            else:
                raise _Invalid(f"neither a split nor a known leaf (kind {kind!r})")
        except _Invalid as exc:
            raise _Invalid(f"{where}: {exc}") from None
    for i in sorted(singles, key=order.__getitem__):
        _prove_block(net, [i], margin, a, clock)
    return (f"{len(seen)} nodes replayed: {counts['split']} splits, "
            f"{counts['enumeration']} enumeration leaves ({counts['sets']} blocks), "
            f"{counts['certificate']} certificate leaves, {len(singles)} singletons; "
            f"decay {float(a)!r}")


def _supply_blocks(ev: Mapping[str, Any], i: str, n: int, p: int, q: int, clock: _Clock
                   ) -> tuple[fmpq_mat, fmpq_mat, fmpq_mat, fmpq_mat]:
    """Storage ``P_i > 0`` and supply ``Q_i >= 0``, ``S_i``, ``R_i`` of subsystem ``i``
    (dissipativity and compositional evidence)."""
    P = _block_of(ev, "P", i, n, n, True)
    Q = _block_of(ev, "Q", i, p, p, True)
    S = _block_of(ev, "S", i, p, q, False)
    R = _block_of(ev, "R", i, q, q, True)
    clock.check(f"checking the local inequality of {i!r}")
    _definite(P, f"P[{i!r}]")
    if not _psd(Q):
        raise _Invalid(f"Q[{i!r}] is not positive semidefinite")
    return P, Q, S, R


def _storage_change(s: Mapping[str, Any], P: fmpq_mat, a: fmpq, discrete: bool
                    ) -> fmpq_mat:
    """The storage's change along ``(x, v)``: ``[[A'^T P + P A', P L], [L^T P, 0]]``
    with ``A' = A + aI`` (continuous), or ``[A' L']^T P [A' L'] - diag(P, 0)`` with
    ``A' = A / (1 - a)``, ``L' = L / (1 - a)`` (discrete: ``V(x[k+1]) - V(x[k])`` of the
    network scaled by ``1 / (1 - a)``)."""
    n, p = s["n"], s["p"]
    if discrete:
        f = fmpq(1) / (fmpq(1) - a)
        AL = _blocks({(0, 0): s["A"] * f, (0, 1): s["L"] * f}, [n], [n, p])
        E = _blocks({(0, 0): _eye(n)}, [n], [n, p])
        return AL.transpose() * P * AL - E.transpose() * P * E
    Ap = _shift(s["A"], a)
    return _blocks({(0, 0): Ap.transpose() * P + P * Ap, (0, 1): P * s["L"],
                    (1, 0): s["L"].transpose() * P}, [n, p], [n, p])


def _dissipativity(net: _Net, part: list[str], ev: Mapping[str, Any], margin: fmpq,
                   clock: _Clock, discrete: bool = False) -> str:
    """Local storage and supply rates with the coupling inequality; ``discrete`` (kind
    ``discrete_dissipativity``): the storage's change per step in the local inequality
    (:func:`_storage_change`), ``a < 1``."""
    a = _number(ev.get("decay"), "decay")
    if a < margin:
        raise _Invalid(f"decay {float(a)!r} < margin {float(margin)!r}")
    if discrete and not a < 1:
        raise _Invalid(f"decay {float(a)!r} >= 1: no contraction margin")
    Q, S, R = {}, {}, {}
    for i in part:
        s = net.sub[i]
        n, p, q = s["n"], s["p"], s["q"]
        P, Q[i], S[i], R[i] = _supply_blocks(ev, i, n, p, q, clock)
        top = _storage_change(s, P, a, discrete)
        F = _blocks({(0, 1): _eye(p), (1, 0): s["W"], (1, 1): s["Z"]}, [p, q], [n, p])
        Pi = _blocks({(0, 0): Q[i], (0, 1): S[i], (1, 0): S[i].transpose(), (1, 1): R[i]},
                     [p, q], [p, q])
        _definite(top - F.transpose() * Pi * F, f"the local inequality of {i!r}", -1)
    ps, qs = [net.sub[i]["p"] for i in part], [net.sub[i]["q"] for i in part]
    Qb = _blocks({(k, k): Q[i] for k, i in enumerate(part)}, ps, ps)
    Sb = _blocks({(k, k): S[i] for k, i in enumerate(part)}, ps, qs)
    Rb = _blocks({(k, k): R[i] for k, i in enumerate(part)}, qs, qs)
    M = net.coupling(part)
    clock.check("checking the coupling inequality")
    _definite(Rb + M.transpose() * Qb * M + M.transpose() * Sb + Sb.transpose() * M,
              "the coupling inequality R + M^T Q M + M^T S + S^T M", -1)
    return f"local and coupling inequalities hold with a = {float(a)!r}"


def _scalars(ev: Mapping[str, Any], key: str, part: list[str]) -> dict[str, fmpq]:
    """``ev[key]``: a number per member of the part (exactly these ids)."""
    d = ev.get(key)
    if not isinstance(d, Mapping) or set(d) != set(part):
        raise _Invalid(f"{key} must give a number for exactly the members of the part")
    return {i: _number(d[i], f"{key}[{i!r}]") for i in part}


def _is_zero(m: fmpq_mat) -> bool:
    return all(x == 0 for x in m.entries())


def _aggregate(net: _Net, part: list[str], ev: Mapping[str, Any], margin: fmpq,
               clock: _Clock, discrete: bool = False) -> str:
    """The aggregate (vector Lyapunov) certificate: local bounds ``mu_i``, coupling bounds
    ``gamma_ij`` and the row test ``mu_i d_i + sum_j gamma_ij d_j + a d_i < 0``.

    ``discrete`` (kind ``discrete_aggregate``): ``mu_i >= 0`` bounds the norm,
    ``Ahat_i^T P_i Ahat_i <= mu_i^2 P_i``, and the row test is
    ``mu_i d_i + sum_j gamma_ij d_j < (1 - a) d_i`` with ``a < 1``: the weighted maximum
    of the ``P_i`` norms contracts by a factor below ``1 - a`` per step on every
    sub-network, so every spectral radius is ``< 1 - a``."""
    kind = "discrete_aggregate" if discrete else "aggregate"
    a = _decay_without_loops(net, part, ev, margin, kind)
    if discrete and not a < 1:
        raise _Invalid(f"decay {float(a)!r} >= 1: no contraction margin")
    inpart = set(part)
    mu, d = _scalars(ev, "mu", part), _scalars(ev, "d", part)
    raw = ev.get("gamma")
    if not isinstance(raw, list):
        raise _Invalid(f"{kind} evidence without a list gamma of [to, from, g]")
    gamma: dict[tuple[str, str], fmpq] = {}
    for e in raw:
        if not (isinstance(e, list) and len(e) == 3 and isinstance(e[0], str)
                and isinstance(e[1], str)):
            raise _Invalid(f"gamma entry {e!r} is not [to, from, g]")
        to, frm = e[0], e[1]
        if to not in inpart or frm not in inpart or to == frm:
            raise _Invalid(f"gamma entry {e!r} does not name two distinct members")
        if (to, frm) in gamma:
            raise _Invalid(f"gamma {to!r} <- {frm!r} is listed twice")
        g = _number(e[2], f"gamma {to!r} <- {frm!r}")
        if g < 0:
            raise _Invalid(f"gamma {to!r} <- {frm!r} is negative")
        gamma[(to, frm)] = g
    P = {}
    for i in part:
        s = net.sub[i]
        P[i] = _block_of(ev, "P", i, s["n"], s["n"], True)
        clock.check(f"checking the local bound of {i!r}")
        _definite(P[i], f"P[{i!r}]")
        if not d[i] > 0:
            raise _Invalid(f"d[{i!r}] is not > 0")
        Ah = s["A"]
        for frm, M in net.into[i]:
            if frm == i:
                Ah = Ah + s["L"] * M * s["W"]
        if discrete:
            if mu[i] < 0:
                raise _Invalid(f"mu[{i!r}] is negative (a norm bound)")
            if not _psd(P[i] * (mu[i] * mu[i]) - Ah.transpose() * P[i] * Ah):
                raise _Invalid(f"local bound of {i!r}: Ahat^T P Ahat <= mu^2 P is false")
            continue
        X = Ah.transpose() * P[i] + P[i] * Ah
        if not _psd(P[i] * (2 * mu[i]) - X):
            raise _Invalid(f"local bound of {i!r}: Ahat^T P + P Ahat <= 2 mu P is false")
    for i in part:
        for j, M in net.into[i]:
            if j == i or j not in inpart:
                continue
            clock.check(f"checking the coupling bound {i!r} <- {j!r}")
            K = net.sub[i]["L"] * M * net.sub[j]["W"]
            if (i, j) not in gamma:
                if _is_zero(K):
                    continue  # gamma_ij = 0 is a valid bound of a zero K_ij
                raise _Invalid(f"no gamma for the coupling {i!r} <- {j!r}")
            g = gamma[(i, j)]
            if not _psd(P[j] * (g * g) - K.transpose() * P[i] * K):
                raise _Invalid(f"coupling bound {i!r} <- {j!r}: K^T P_i K <= gamma^2 P_j "
                               "is false")
    # continuous: mu_i d_i + sum_j gamma_ij d_j + a d_i < 0; discrete: the same sum
    # minus (1 - a) d_i < 0
    rows = {i: mu[i] * d[i] - (1 - a) * d[i] if discrete else mu[i] * d[i] + a * d[i]
            for i in part}
    for (i, j), g in gamma.items():
        rows[i] += g * d[j]
    if bad := [i for i in part if not rows[i] < 0]:
        test = ("mu_i d_i + sum_j gamma_ij d_j < (1 - a) d_i" if discrete else
                "mu_i d_i + sum_j gamma_ij d_j + a d_i < 0")
        raise _Invalid(f"row test {test} fails for {_name(bad)}")
    return (f"{len(part)} local bounds, {len(gamma)} coupling bounds and the row test of "
            f"{'I - G' if discrete else '-G'} hold with a = {float(a)!r}")


def _compositional(net: _Net, part: list[str], ev: Mapping[str, Any], margin: fmpq,
                   clock: _Clock, discrete: bool = False) -> str:
    """The compositional dissipativity certificate: local inequalities with margins
    ``tau_i`` and the weak diagonal dominance of ``H`` (assembled block-sparse).
    ``discrete`` (kind ``discrete_compositional``): the storage's change per step of the
    network scaled by ``1 / (1 - a)`` in the local inequality (:func:`_storage_change`),
    ``a < 1``; ``H`` is the same."""
    kind = "discrete_compositional" if discrete else "compositional"
    a = _decay_without_loops(net, part, ev, margin, kind)
    if discrete and not a < 1:
        raise _Invalid(f"decay {float(a)!r} >= 1: no contraction margin")
    tau = _scalars(ev, "tau", part)
    Q, S, R = {}, {}, {}
    for i in part:
        s = net.sub[i]
        n, p, q = s["n"], s["p"], s["q"]
        P, Q[i], S[i], R[i] = _supply_blocks(ev, i, n, p, q, clock)
        if not tau[i] > 0:
            raise _Invalid(f"tau[{i!r}] is not > 0")
        top = _storage_change(s, P, a, discrete) + _blocks(
            {(0, 0): _eye(n) * tau[i]}, [n, p], [n, p])
        F = _blocks({(0, 1): _eye(p), (1, 0): s["W"]}, [p, q], [n, p])
        Pi = _blocks({(0, 0): Q[i], (0, 1): S[i], (1, 0): S[i].transpose(), (1, 1): R[i]},
                     [p, q], [p, q])
        if not _psd(F.transpose() * Pi * F - top):
            raise _Invalid(f"the local inequality of {i!r} with margin tau is false")
    # H = M^T Q M + M^T S + S^T M + R by blocks (j, l) of w-channels, M = M_CC
    inpart = set(part)
    H: dict[str, dict[str, fmpq_mat]] = {i: {} for i in part}  # block row j: {l: H_jl}

    def add(j: str, l_: str, X: fmpq_mat) -> None:
        H[j][l_] = H[j][l_] + X if l_ in H[j] else X

    for k in part:
        clock.check("assembling H")
        into = [(j, M) for j, M in net.into[k] if j in inpart]
        for j, Mj in into:
            MQ = Mj.transpose() * Q[k]
            for l_, Ml in into:
                add(j, l_, MQ * Ml)
            add(j, k, Mj.transpose() * S[k])
            add(k, j, S[k].transpose() * Mj)
        add(k, k, R[k])
    zero = fmpq(0)
    for j in part:
        clock.check("checking the diagonal dominance of H")
        for t in range(net.sub[j]["q"]):
            hrr = H[j][j][t, t]
            off = sum((abs(X[t, c]) for l_, X in H[j].items() for c in range(X.ncols())
                       if (l_, c) != (j, t)), zero)
            if not (hrr <= 0 and -hrr >= off):
                raise _Invalid(f"H is not weakly diagonally dominant with h_rr <= 0 in row "
                               f"{t} of {j!r}")
    return (f"local inequalities (margins tau_i > 0) and the weak diagonal dominance of H "
            f"hold with a = {float(a)!r}")


def _local(net: _Net, cert: Mapping[str, Any]) -> dict[str, fmpq_mat]:
    """``A_i + H_i C_i`` of a retrofit_verification certificate (gains checked by hash)."""
    g = cert.get("gains")
    if not isinstance(g, Mapping) or set(g) != set(net.ids):
        raise _Invalid("'gains' must give H_i for every subsystem")
    rows = {i: _block_of(cert, "gains", i, net.sub[i]["n"], net.sub[i]["l"], False)
            for i in net.ids}
    text = json.dumps({"gains": {i: _rows(g[i], "gains") for i in g}}, sort_keys=True,
                      separators=(",", ":"), ensure_ascii=True, allow_nan=False)
    if hashlib.sha256(text.encode("utf-8")).hexdigest() != cert.get("gains_sha256"):
        raise _Invalid("gains_sha256 does not match the gains")
    return {i: net.sub[i]["A"] + rows[i] * net.sub[i]["C"] for i in net.ids}


def _witness(net: _Net, cert: Mapping[str, Any], margin: fmpq) -> tuple[list[str], str, str]:
    w = cert.get("witness")
    if not isinstance(w, Mapping):
        raise _Invalid("verdict 'fails' without a witness")
    J, kind = w.get("subsystems"), w.get("kind")
    if not _ids(J) or len(set(J)) != len(J) or not set(J) <= set(net.ids):
        raise _Invalid(f"witness subsystems {J!r} are not distinct ids of the system")
    name, m = _name(J), repr(float(margin))
    disc = net.dt is not None
    if kind == "local_unstable" and cert.get("claim") == "retrofit_verification" and len(J) == 1:
        if _stable(_local(net, cert)[J[0]], margin, disc):
            raise _Invalid(f"witness {name}: A_i + H_i C_i is stable against margin {m}")
        return J, kind, (f"{name}: A_i + H_i C_i has an eigenvalue of modulus >= 1 - {m}"
                         if disc else f"{name}: A_i + H_i C_i + {m} I is not strictly Hurwitz")
    det, A = net.closed(J)
    if kind == "ill_posed":
        if det != 0:
            raise _Invalid(f"witness {name} is well-posed: det(I - Z M) = {float(det):.6g} != 0")
        return J, kind, f"{name} is ill-posed: det(I - Z M) = 0 exactly"
    if kind == "unstable":
        if A is None:
            raise _Invalid(f"witness {name} is ill-posed, not unstable")
        if _stable(A, margin, disc):
            raise _Invalid(f"witness {name} is stable: every eigenvalue of A_cl has "
                           + (f"modulus < 1 - {m}" if disc else f"real part < -{m}"))
        if disc:
            return J, kind, (f"{name} is unstable: A_cl has an eigenvalue of modulus >= "
                             f"1 - {m} (exact Schur test)")
        return J, kind, (f"{name} is unstable: A_cl + {m} I is not strictly Hurwitz "
                         "(a Hurwitz determinant <= 0)")
    raise _Invalid(f"unknown witness kind {kind!r}")


def _check_local(net: _Net, cert: Mapping[str, Any], margin: fmpq, cm: fmpq | None) -> str:
    loc = _local(net, cert)
    listed = [e.get("subsystems") if isinstance(e, Mapping) else None
              for e in cert.get("local") or []]
    if sorted(map(str, listed)) != sorted(str([i]) for i in net.ids):
        raise _Invalid("'local' must list every subsystem once")
    disc = net.dt is not None
    for i, A in loc.items():
        if not _stable(A, margin, disc):
            raise _Invalid(f"A_i + H_i C_i of {i!r} is not stable against the margin")
        ok = True if cm is None or cm <= margin else _at_most(A, cm, disc)
        if not ok:
            msg = f"A_i + H_i C_i of {i!r}: abscissa <= -certified_margin"
            raise _Invalid(msg + " is false") if ok is False else _Undecided(msg + " open")
    return f"{len(loc)} local blocks A_i + H_i C_i stable (exact)"


def _evidence(part: Mapping[str, Any]) -> Mapping[str, Any]:
    ev = part.get("evidence")
    return ev if isinstance(ev, Mapping) else {}


def _ids(x: Any) -> TypeGuard[list[str]]:
    """A nonempty list of strings."""
    return isinstance(x, list) and bool(x) and all(isinstance(i, str) for i in x)


def _name(ids: Any) -> str:
    ids = sorted(ids) if isinstance(ids, set | frozenset) else list(ids)
    more = f", ... (+{len(ids) - 8} more)" if len(ids) > 8 else ""
    return "{" + ", ".join(map(str, ids[:8])) + more + "}"


def _parts_problem(net: _Net, raw: list[Any]) -> str:
    """'' when the parts are the strongly connected components, each once; else what is off."""
    if any(not isinstance(p, Mapping) or not _ids(p.get("subsystems")) or
           len(set(p["subsystems"])) != len(p["subsystems"]) for p in raw):
        return "a part is not {subsystems: [distinct ids], evidence}"
    listed, sccs = [frozenset(p["subsystems"]) for p in raw], _sccs(net)
    if extra := set(listed) - sccs:
        return f"part {_name(min(extra, key=sorted))} is not a strongly connected component"
    if missing := sccs - set(listed):
        return f"the component {_name(min(missing, key=sorted))} has no part"
    return "a component is listed twice" if len(listed) != len(sccs) else ""


# --------------------------------------------------------------------------- audit

#: The evidence kinds that prove discrete-time stability (enumeration first: it is the
#: one kind of both time bases).
_DISCRETE_KINDS = ("enumeration", "stein", "discrete_aggregate", "discrete_dissipativity",
                   "discrete_compositional")


def audit(system: Any, certificate: Any, *, budget: float | None = 60.0) -> AuditResult:
    """Re-check a certificate against a system, independently of the checker.

    Parameters
    ----------
    system, certificate : str, path-like or dict
        The ``retro-lmi/system@1`` and ``retro-lmi/certificate@1`` documents (claim
        ``assumption1`` or ``retrofit_verification``).
    budget : float or None
        Seconds; past it the audit stops with status ``undecided``. None: no limit.

    Returns
    -------
    AuditResult
        ``valid`` (exit 0): the certificate proves its verdict for this system;
        ``invalid`` (1): it does not; ``undecided`` (3): the audit could not tell.

    Raises
    ------
    AuditInputError
        An unreadable file, not JSON, a wrong ``format``, a malformed system.
    """
    clock = _Clock(budget)
    sysd = _load(system, "system", SYSTEM_FORMAT)
    cert = _load(certificate, "certificate", CERTIFICATE_FORMAT)
    sha = system_sha256(sysd)
    verdict, claim = cert.get("verdict"), cert.get("claim")
    parts: list[dict[str, Any]] = []

    def done(status: str, reason: str) -> AuditResult:
        return AuditResult(status, _EXIT[status], reason, verdict, parts, sha,
                           time.monotonic() - clock.start)

    named = cert.get("system")
    cs = named.get("sha256") if isinstance(named, Mapping) else None
    if not isinstance(cs, str):
        return done("invalid", "the certificate names no system sha256")
    if cs != sha:
        return done("invalid", f"certificate is for system sha256 {cs[:12]}…, "
                               f"this system is {sha[:12]}…")
    if claim not in ("assumption1", "retrofit_verification"):
        return done("invalid", f"unknown claim {claim!r}")
    net = _Net(_canonical(sysd))
    what = "Assumption 1" if claim == "assumption1" else "the retrofit verification"
    try:
        margin = _number(cert.get("margin"), "margin")
        if margin < 0:
            raise _Invalid("margin < 0")
        cmx = cert.get("certified_margin")
        cm = None if cmx is None or verdict != "holds" else _number(cmx, "certified_margin")
        if verdict == "undecided":
            raise _Invalid("verdict 'undecided': nothing to prove")
        if verdict not in ("holds", "fails"):
            raise _Invalid(f"unknown verdict {verdict!r}")
        if verdict == "fails":
            J, wkind, detail = _witness(net, cert, margin)
            parts.append({"subsystems": J, "kind": wkind, "status": "valid", "detail": detail})
            return done("valid", f"{what} fails: {detail}")
        raw: list[Any] = cert["parts"] if isinstance(cert.get("parts"), list) else [None]
        if problem := _parts_problem(net, raw):
            raise _Invalid(f"the parts are not the strongly connected components: {problem}")
    except _Invalid as exc:
        return done("invalid", str(exc))
    order = {i: k for k, i in enumerate(net.ids)}
    for k, p in enumerate(raw):
        part = sorted(p["subsystems"], key=order.__getitem__)
        ev = _evidence(p)
        kind = ev.get("kind")
        entry: dict[str, Any] = {"subsystems": part, "kind": kind, "status": "valid"}
        parts.append(entry)
        try:
            clock.check(f"starting part {k + 1} of {len(raw)}")
            if net.dt is not None and kind not in _DISCRETE_KINDS:
                raise _Invalid(f"{kind} evidence is a continuous-time certificate; the "
                               f"system is discrete (dt = {net.dt!r}): only "
                               f"{', '.join(_DISCRETE_KINDS)} evidence apply")
            if net.dt is None and kind in _DISCRETE_KINDS[1:]:
                raise _Invalid(f"{kind} evidence is a discrete-time certificate; the "
                               "system is continuous")
            if kind in ("lyapunov", "dissipativity", "pattern", "branch_and_bound",
                        "aggregate", "compositional", *_DISCRETE_KINDS[1:]) and \
                    cm is not None and \
                    cm > _number(ev.get("decay"), "decay"):
                raise _Invalid(f"certified_margin {float(cm)!r} > decay {ev.get('decay')!r}")
            if kind == "enumeration":
                entry["detail"] = _enumeration(net, part, ev, margin, cm, clock)
            elif kind == "lyapunov":
                entry["detail"] = _lyapunov(net, part, ev, margin, clock)
            elif kind == "stein":
                entry["detail"] = _stein(net, part, ev, margin, clock)
            elif kind in ("dissipativity", "discrete_dissipativity"):
                entry["detail"] = _dissipativity(net, part, ev, margin, clock,
                                                 discrete=kind == "discrete_dissipativity")
            elif kind == "pattern":
                entry["detail"] = _pattern(net, part, ev, margin, clock)
            elif kind == "branch_and_bound":
                entry["detail"] = _branch_and_bound(net, part, ev, margin, clock)
            elif kind in ("aggregate", "discrete_aggregate"):
                entry["detail"] = _aggregate(net, part, ev, margin, clock,
                                             discrete=kind == "discrete_aggregate")
            elif kind in ("compositional", "discrete_compositional"):
                entry["detail"] = _compositional(net, part, ev, margin, clock,
                                                 discrete=kind == "discrete_compositional")
            else:
                raise _Undecided(f"evidence kind {kind!r} is unknown to this audit")
        except _Invalid as exc:
            entry.update(status="invalid", detail=str(exc))
            return done("invalid", f"part {_name(part)} ({kind}): {exc}")
        except (_Undecided, _OverBudget, RecursionError) as exc:
            entry.update(status="undecided", detail=str(exc))
            if isinstance(exc, _OverBudget):
                parts.extend({"subsystems": sorted(q["subsystems"], key=order.__getitem__),
                              "kind": _evidence(q).get("kind"), "status": "undecided",
                              "detail": "not checked (budget)"} for q in raw[k + 1:])
                return done("undecided", f"{exc}; {len(raw) - k} of {len(raw)} parts left")
    if claim == "retrofit_verification":
        try:
            parts.append({"subsystems": list(net.ids), "kind": "local", "status": "valid",
                          "detail": _check_local(net, cert, margin, cm)})
        except _Invalid as exc:
            return done("invalid", f"retrofit: {exc}")
        except _Undecided as exc:
            parts.append({"subsystems": list(net.ids), "kind": "local",
                          "status": "undecided", "detail": str(exc)})
    if undecided := [e for e in parts if e["status"] == "undecided"]:
        e = undecided[0]
        return done("undecided", f"part {_name(e['subsystems'])}: {e['detail']}")
    kinds = sorted({str(e["kind"]) for e in parts})
    cmt = "" if cm is None else f", certified margin {float(cm)!r}"
    return done("valid", f"{what} holds (margin {float(margin)!r}{cmt}): {len(raw)} strongly "
                         f"connected part{'s' * (len(raw) != 1)} proved ({', '.join(kinds)})")
