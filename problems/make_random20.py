"""Write ``random20.toml``: 20 initial states around the hanging equilibrium (fixed seed).

Angles uniform within +-0.5 rad of ``(pi, 0)``, momenta uniform in ``[-1, 1]``; beta = 4 N m,
eps = 0.1 J on the paper's model. Run ``python problems/make_random20.py`` to regenerate
(the output is deterministic: NumPy's PCG64 with seed 20261212).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

SEED = 20261212


def main() -> str:
    rng = np.random.default_rng(SEED)
    angles = np.array([math.pi, 0.0]) + rng.uniform(-0.5, 0.5, size=(20, 2))
    momenta = rng.uniform(-1.0, 1.0, size=(20, 2))
    lines = [
        "# 20 random initial states around the hanging position, written by make_random20.py",
        f"# (numpy default_rng({SEED})): z1 - pi and z2 uniform in [-0.5, 0.5] rad, p1 and p2",
        "# uniform in [-1, 1] kg m^2/s; the paper's model, beta = 4 N m, eps = 0.1 J.",
        'name = "random20"',
        "",
        "[defaults]",
        'model = "banavar_mahindrakar"',
        "beta = 4.0",
        "eps = 0.1",
        "delta = 0.01",
    ]
    for i in range(20):
        z = [*angles[i], *momenta[i]]
        lines += [
            "",
            "[[case]]",
            f'name = "random20_{i + 1:02d}"',
            "z0 = [" + ", ".join(f"{v:.15g}" for v in z) + "]",
        ]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    out = Path(__file__).with_name("random20.toml")
    out.write_text(main())
    print(f"wrote {out}")
