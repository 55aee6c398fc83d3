"""Write ``ecu/pulsation_table.json``: the eq. (13) filter's designs for the default ``PulsationParams``.

The ECU designs its pulsation filter (a table of biquads over the cut-off
grid) with scipy.signal, whose import costs about 0.7 s in every process
that makes a filter: every ``wgbench`` run, ECU node and sweep worker.  The
default parameter set's table is stored instead; ``tests/test_pulsation_table.py``
designs it again with scipy and fails when the two differ by more than
:data:`TOLERANCE`::

    python tools/gen_pulsation_table.py          # rewrite ecu/pulsation_table.json
    python tools/gen_pulsation_table.py --check  # exit 1 if it differs from scipy's design
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "ecu" / "pulsation_table.json"
COMMAND = "python tools/gen_pulsation_table.py"
TOLERANCE = 1e-12  # coefficients (order 1) and group delays (s): scipy's own rounding across versions


def render() -> str:
    """The text of ``ecu/pulsation_table.json``, designed now with scipy (floats as their repr: exact)."""
    import scipy

    from ecu.pulsation import PulsationParams, params_key, scipy_table

    p = PulsationParams()
    table = {
        "about": "designs of the eq. (13) pulsation filter for the default PulsationParams: cut-off Hz, "
        "sections (b0, b1, b2, a1, a2), sosfilt_zi state, DC group delay s",
        "generated_by": f"{COMMAND} with scipy {scipy.__version__}; checked by tests/test_pulsation_table.py",
        "params": [list(pair) for pair in params_key(p)],
        "designs": [[d.f_hz, d.sections, d.zi, d.tau_s] for d in scipy_table(p)],
    }
    lines = ["{"]
    for key in ("about", "generated_by"):
        lines.append(f" {json.dumps(key)}: {json.dumps(table[key])},")
    for key in ("params", "designs"):  # one entry a line
        lines.append(f" {json.dumps(key)}: [")
        lines += [f"  {json.dumps(entry)}," for entry in table[key]]
        lines[-1] = lines[-1].rstrip(",")
        lines.append(" ]," if key == "params" else " ]")
    lines.append("}")
    return "\n".join(lines) + "\n"


def differences() -> list[str]:
    """Where the stored table and scipy's design of the default parameters differ beyond TOLERANCE."""
    from ecu.pulsation import PulsationParams, scipy_table, stored_table

    p = PulsationParams()
    stored = stored_table(p)
    if stored is None:
        return ["ecu/pulsation_table.json holds another parameter set than the default PulsationParams"]
    fresh = scipy_table(p)
    if len(stored) != len(fresh):
        return [f"{len(stored)} stored designs, scipy gives {len(fresh)}"]
    bad = []
    for a, b in zip(stored, fresh, strict=True):
        numbers_a = [a.f_hz, a.tau_s, *(v for s in a.sections for v in s), *(v for z in a.zi for v in z)]
        numbers_b = [b.f_hz, b.tau_s, *(v for s in b.sections for v in s), *(v for z in b.zi for v in z)]
        worst = max(abs(x - y) for x, y in zip(numbers_a, numbers_b, strict=True))
        if len(numbers_a) != len(numbers_b) or worst > TOLERANCE:
            bad.append(f"{b.f_hz} Hz: differs by {worst:.3g}")
    return bad


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="exit 1 if the stored table differs from scipy's")
    args = parser.parse_args(argv)
    if args.check:
        bad = differences()
        for line in bad:
            print(f"{OUT.relative_to(ROOT)}: {line}; run: {COMMAND}", file=sys.stderr)
        return 1 if bad else 0
    OUT.write_text(render())
    print(f"wrote {OUT.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    sys.exit(main())
