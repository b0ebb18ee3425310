"""The compiled world models against their documented physics: free-jet law, jet direction,
batch independence, partial resets and determinism across processes (no second implementation
to compare with: each number is checked against an analytic answer or an invariance)."""

import hashlib
import math
import subprocess
import sys

import numpy as np
import pytest

from quadsmc_gym.contracts import State
from quadsmc_gym.world.fan import CORE_LENGTH_RATIO, SPREAD_RATE, FanJet
from quadsmc_gym.world.sensors import VIO_IMU, SensorModel
from quadsmc_gym.world.turbulence import ChamberTurbulence


def _on_axis(fan: FanJet, x: float, r: float = 0.0) -> np.ndarray:
    """The point at axial x, radial r (perpendicular to the axis in the horizontal plane)."""
    e = fan.axis
    perp = np.array([-e[1], e[0], 0.0]) / math.hypot(e[0], e[1])
    return (np.asarray(fan.position) + x * e + r * perp)[None, :]


@pytest.mark.parametrize("x_over_d", [3.0, 18.6])  # inside the core, 3 x_c downstream
def test_fan_centreline_speed_and_half_speed_radius_follow_the_free_jet_law(x_over_d):
    fan = FanJet(chamber=None)
    d = fan.diameter
    x = x_over_d * d
    u0 = fan.exit_speed
    # the documented law: U_c = U0 in the core (x < K D), U0 K D / x beyond
    uc_law = u0 if x < CORE_LENGTH_RATIO * d else u0 * CORE_LENGTH_RATIO * d / x
    uc = np.linalg.norm(fan.velocity(0.0, _on_axis(fan, x))[0])
    assert uc == pytest.approx(uc_law, rel=1e-12)
    # half-speed radius: r_c + sqrt(2 ln 2) sigma, sigma = C x, r_c from the momentum balance
    sig = SPREAD_RATE * x
    rc = 0.0
    if x < CORE_LENGTH_RATIO * d:
        rc = 0.5 * (math.sqrt(d * d - (4.0 - math.pi) * sig * sig) - math.sqrt(math.pi) * sig)
    r_half_law = rc + math.sqrt(2.0 * math.log(2.0)) * sig
    lo, hi = 0.0, 1.0  # bisect the measured speed for half its centreline value
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        u = np.linalg.norm(fan.velocity(0.0, _on_axis(fan, x, mid))[0])
        lo, hi = (mid, hi) if u > 0.5 * uc else (lo, mid)
    assert lo == pytest.approx(r_half_law, rel=1e-9)
    assert float(fan.half_width(x)) == pytest.approx(r_half_law, rel=1e-12)


def test_fan_blows_along_minus_x_ned():
    fan = FanJet(position=(0.9, 0.0, -1.0), target=(0.0, 0.0, -1.0))
    v = fan.velocity(0.0, np.array([[0.3, 0.0, -1.0], [-0.5, 0.0, -1.0]]))
    assert (v[:, 0] < -1.0).all()  # blowing towards -X (south)
    np.testing.assert_allclose(v[:, 1:], 0.0, atol=1e-12)
    behind = fan.velocity(0.0, np.array([[1.0, 0.0, -1.0]]))  # behind the nozzle plane
    np.testing.assert_array_equal(behind, 0.0)


def _turb_run(n: int, seeds: list[int], rows: list[int], steps: int = 40) -> np.ndarray:
    """(steps, n, 3) velocities of fan + turbulence for vehicles seeded per row."""
    fan = FanJet()
    w = fan + ChamberTurbulence(jet=fan)
    w.reset(n, seeds)
    pos = np.tile([0.05, 0.02, -1.0], (n, 1)) + 0.01 * np.arange(n)[:, None]
    out = []
    for k in range(steps):
        out.append(w.velocity(0.004 * k, pos + 0.001 * k))
    return np.array(out)[:, rows]


def test_turbulence_of_a_vehicle_does_not_depend_on_n_or_its_row():
    in_batch = _turb_run(5, [1, 2, 3, 42, 5], [3])
    # same positions: row 3 in the batch sits at +0.03 m; redo alone there
    fan = FanJet()
    w = fan + ChamberTurbulence(jet=fan)
    w.reset(1, [42])
    pos = np.array([[0.05 + 0.03, 0.02 + 0.03, -1.0 + 0.03]])
    alone = np.array([w.velocity(0.004 * k, pos + 0.001 * k) for k in range(40)])
    assert alone.tobytes() == in_batch.tobytes()


def test_partial_reset_leaves_other_rows_bit_identical():
    n = 4
    pos = np.tile([0.0, 0.1, -1.0], (n, 1))
    a = ChamberTurbulence(jet=FanJet())
    b = ChamberTurbulence(jet=FanJet())
    sa, sb = SensorModel(), SensorModel()
    for f in (a, b):
        f.reset(n, [7, 8, 9, 10])
    for s in (sa, sb):
        s.reset(n, [7, 8, 9, 10])
    for k in range(30):
        if k == 10:
            b.reset(n, [99], ids=[2])
            sb.reset(n, [99], ids=[2])
        va, vb = a.velocity(0.004 * k, pos), b.velocity(0.004 * k, pos)
        st = State(t=0.004 * k, pos=pos, vel=pos * 0.5, euler=pos * 0.1, rates=pos * 0.2,
                   motors=np.full((n, 4), 0.5))
        ea, eb = sa.measure(st), sb.measure(st)
        keep = [0, 1, 3]
        assert va[keep].tobytes() == vb[keep].tobytes()
        assert ea.pos[keep].tobytes() == eb.pos[keep].tobytes()
        assert ea.rates[keep].tobytes() == eb.rates[keep].tobytes()
        if k > 10:
            assert va[2].tobytes() != vb[2].tobytes()  # the reset row did restart
            assert ea.pos[2].tobytes() != eb.pos[2].tobytes()


def test_sensor_estimate_of_a_vehicle_does_not_depend_on_n_or_its_row():
    def run(n, seeds, row):
        s = SensorModel(VIO_IMU)
        s.reset(n, seeds)
        out = []
        for k in range(30):
            p = np.tile([0.1 * k, 0.0, -1.0], (n, 1))
            est = s.measure(State(t=0.004 * k, pos=p, vel=p, euler=p * 0.01, rates=p,
                                  motors=np.zeros((n, 4))))
            out.append(np.stack([est.pos[row], est.vel[row], est.euler[row], est.rates[row]]))
        return np.array(out)

    assert run(1, [5], 0).tobytes() == run(6, [0, 1, 2, 3, 5, 4], 4).tobytes()


_DIGEST = """
import hashlib, numpy as np
from quadsmc_gym.contracts import State
from quadsmc_gym.world.fan import FanJet
from quadsmc_gym.world.sensors import SensorModel
from quadsmc_gym.world.turbulence import ChamberTurbulence
fan = FanJet(); w = fan + ChamberTurbulence(jet=fan); w.reset(3, 123)
s = SensorModel(); s.reset(3, 321)
h = hashlib.sha256()
pos = np.array([[0.0, 0.0, -1.0], [0.3, -0.2, -0.5], [-0.8, 0.9, -2.0]])
for k in range(50):
    h.update(w.velocity(0.004 * k, pos).tobytes())
    e = s.measure(State(t=0.0, pos=pos, vel=pos, euler=pos, rates=pos, motors=np.zeros((3, 4))))
    h.update(e.pos.tobytes() + e.vel.tobytes() + e.euler.tobytes() + e.rates.tobytes())
print(h.hexdigest())
"""


def test_same_seed_same_numbers_in_a_fresh_process():
    ns: dict = {}
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        exec(_DIGEST, ns)
    here = buf.getvalue().strip()
    there = subprocess.run([sys.executable, "-c", _DIGEST], capture_output=True, text=True,
                           check=True).stdout.strip()
    assert here == there and len(here) == 64
    assert hashlib.sha256(b"").hexdigest() != here
