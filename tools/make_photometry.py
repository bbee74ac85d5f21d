"""Write the two example photometry files of examples/photometry/ from one analytic distribution.

    I(C, gamma) = I0 [cos(gamma) + k sin^2(gamma) cos(gamma) (1 + e cos 2C)],  gamma <= 90 deg,
    I = 0 above the horizontal,

a Lambertian (m = 1) plus a "batwing" term that peaks near gamma = 55 deg and is stronger in
the C0-C180 plane than in the C90-C270 plane (k = 1.5, e = 0.3). It is symmetric about both
the C0-C180 and the C90-C270 planes, so the IES file stores horizontal angles 0-90 and the
EULUMDAT file uses Isym = 4 (planes C0..C90). Both sample the same (C, gamma) grid: C every
15 deg, gamma every 2.5 deg from 0 to 90, so their interpolants are identical.

The IES file is in absolute candela for a 3000 lm luminaire (lumens per lamp = -1); the
EULUMDAT file in cd per 1000 lm. isci normalises both to unit flux, so they give the same
illuminance. Run: ``python tools/make_photometry.py [OUTDIR]`` (default examples/photometry).
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))
from isci.physics.luminaire import format_ies, format_ldt  # noqa: E402

K, E = 1.5, 0.3
C_STEP, G_STEP = 15.0, 2.5


def shape(c_deg, gamma_deg):
    """Relative intensity of the example distribution (1 at the nadir)."""
    c = np.radians(c_deg)
    g = np.radians(gamma_deg)
    v = np.cos(g) + K * np.sin(g) ** 2 * np.cos(g) * (1.0 + E * np.cos(2.0 * c))
    return np.where(np.asarray(gamma_deg) >= 90.0, 0.0, v)


def flux_exact(i0=1.0):
    """Flux of the analytic distribution, lm for I0 in cd:
    int cos dOmega = pi; int sin^2 cos dOmega = 2 pi / 4 (the cos 2C term integrates to 0)."""
    return i0 * (math.pi + K * 2.0 * math.pi * 0.25)


def main(out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    gamma = np.arange(0.0, 90.0 + 1e-9, G_STEP)
    c_q = np.arange(0.0, 90.0 + 1e-9, C_STEP)  # quadrant planes stored
    rel = shape(c_q[:, None], gamma[None, :])
    i0_abs = 3000.0 / flux_exact()  # cd at the nadir of a 3000 lm luminaire
    ies = format_ies(c_q, gamma, i0_abs * rel, lumens_per_lamp=-1.0,
                     keywords={"TEST": "isci analytic example (tools/make_photometry.py)",
                               "MANUFAC": "isci (synthetic, no third-party data)",
                               "LUMINAIRE": "cos + 1.5 sin^2 cos (1 + 0.3 cos 2C) batwing, 3000 lm"})
    (out / "batwing.ies").write_text(ies)
    mc = int(round(360.0 / C_STEP))
    c_all = np.arange(mc) * C_STEP
    i0_klm = 1000.0 / flux_exact()
    ldt = format_ldt(4, mc, c_all, gamma, i0_klm * rel, name="isci batwing example", lamp_flux_lm=1000.0)
    (out / "batwing.ldt").write_text(ldt)
    print(f"wrote {out / 'batwing.ies'} and {out / 'batwing.ldt'}")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).resolve().parents[1] / "examples" / "photometry")
