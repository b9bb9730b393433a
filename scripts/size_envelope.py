"""How far the spring deflects on the way from rest into every steady motion: the numbers
behind VibroBot-v1's default envelope (docs/physical_envelope.md).

For every phase shift on a grid, both detuning signs, the nominal prototype (36) and every
corner of the domain randomisation of ``configs/env/domain_randomized.yaml``, the
exact ODE runs from rest to ``--t-end`` and records the extreme deflections ``x2 - x1`` of
the transient and of the steady motion (t > ``--t-steady``), in units of the rotor arm l.

    python scripts/size_envelope.py            # prints the table of docs/physical_envelope.md
"""

from __future__ import annotations

import argparse
import itertools
import math

import numpy as np

from vibrobot_env import VibroParams, simulate
from vibrobot_env.config import load_config, make_config


def plants() -> list[tuple[str, VibroParams]]:
    """The nominal plant and every corner of the packaged domain randomisation."""
    nominal = VibroParams.prototype()
    ranges = load_config("domain_randomized")["domain_randomization"]
    keys = sorted(k for k, v in ranges.items() if v is not None)
    corners = [
        ("randomised corner", nominal.replace(**dict(zip(keys, combo, strict=True))))
        for combo in itertools.product(*[ranges[k] for k in keys])
    ]
    return [("nominal", nominal), *corners]


def extremes(n_phi: int, t_end: float, t_steady: float, dt: float) -> list[dict]:
    t = np.arange(0.0, t_end, dt)
    rows = []
    for label, prm in plants():
        for sign in (1, -1):
            for phi0 in np.linspace(0.0, math.pi, n_phi):
                d = (lambda tr: tr.x2 - tr.x1)(simulate(prm, phi0, sign, t))
                steady = d[t > t_steady]
                rows.append(
                    {
                        "plant": label,
                        "params": prm,
                        "sign": sign,
                        "phi0": phi0,
                        "transient": float(np.abs(d).max()),
                        "steady": float(np.abs(steady).max()),
                    }
                )
    return rows


def table(rows: list[dict], envelope: float) -> str:
    lines = [
        "| plants | largest \\|x2 - x1\\| from rest (transient) | steady | where | margin to "
        f"the envelope ({envelope:g} l) |",
        "|---|---|---|---|---|",
    ]
    for name, pick in (
        ("nominal", lambda r: r["plant"] == "nominal"),
        ("nominal and all 16 randomised corners", lambda r: True),
    ):
        sel = [r for r in rows if pick(r)]
        worst = max(sel, key=lambda r: r["transient"])
        steady = max(r["steady"] for r in sel)
        where = f"phi0 = {worst['phi0']:.3f}, sign {worst['sign']:+d}, {worst['params']}"
        lines.append(
            f"| {name} | {worst['transient']:.2f} l | {steady:.2f} l | {where} | "
            f"{100 * (envelope / worst['transient'] - 1):.0f} % |"
        )
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n-phi", type=int, default=17)
    ap.add_argument("--t-end", type=float, default=1500.0)
    ap.add_argument("--t-steady", type=float, default=1000.0)
    ap.add_argument("--dt", type=float, default=0.02)
    args = ap.parse_args()
    envelope = min(make_config()["envelope"].values())
    print(table(extremes(args.n_phi, args.t_end, args.t_steady, args.dt), envelope))


if __name__ == "__main__":
    main()
