"""Laps of the kinds users bring run through the main job (#35 item 2): a 2 g circuit lap logged
at 20 Hz and at 100 Hz (written in g and km/h, as a logger does), a lap with sharp jerks, a
skidpad, and a lap made from a track file of our own with another car's limits. Every stage
converges; where the 5 ms step is not accurate on such a lap the step is halved, said, and
recorded. (The whole main job on each of these laps, quick and full, is run by hand for the issue
note: about a minute each, too long for the suite.)"""

import json

import numpy as np
import pytest

from damper_casadi.cli import main
from damper_casadi.inputs.lapsim import CarLimits, simulate_lap
from damper_casadi.inputs.tracks import load_track

G0 = 9.80665


def _logged(lap, path, rate_hz):
    """``lap`` as a logger writes it: sampled at ``rate_hz``, accelerations in g, speed in km/h."""
    t = np.arange(0.0, lap.t[-1], 1.0 / rate_hz)
    cols = {"time [s]": t, "ay [g]": np.interp(t, lap.t, lap.ay) / G0, "ax [g]": np.interp(t, lap.t, lap.ax) / G0,
            "az [g]": np.interp(t, lap.t, lap.az) / G0, "speed [km/h]": np.interp(t, lap.t, lap.speed) * 3.6}
    with open(path, "w") as f:
        f.write(",".join(cols) + "\n")
        for row in zip(*cols.values()):
            f.write(",".join(f"{x:.6g}" for x in row) + "\n")
    return path


def _track_csv(path):
    """A closed x,y track of our own: a 120 m by 60 m rounded rectangle with a chicane."""
    s = np.linspace(0, 2 * np.pi, 400, endpoint=False)
    x = 60 * np.cos(s) + 8 * np.sin(3 * s)
    y = 30 * np.sin(s)
    path.write_text("x_m,y_m\n" + "\n".join(f"{a:.4f},{b:.4f}" for a, b in zip(x, y)) + "\n")
    return path


@pytest.fixture(scope="module")
def laps(tmp_path_factory):
    d = tmp_path_factory.mktemp("laps")
    fast = CarLimits(ay_max_g=2.0, ax_traction_g=1.2, ax_brake_g=2.0, power_w=80e3, v_max=200 / 3.6)
    circuit = simulate_lap(load_track("FSG"), car=fast, laps=1, dt=0.01).lap
    jerky = simulate_lap(load_track("FSG"), car=CarLimits(ay_max_g=1.8, max_jerk=None), laps=1, dt=0.005).lap
    skid = simulate_lap(load_track("skidpad"), laps=1, dt=0.01).lap
    own = simulate_lap(load_track(str(_track_csv(d / "track.csv"))), car=CarLimits(ay_max_g=1.3, power_w=30e3),
                       laps=1, dt=0.01).lap
    out = {"circuit_20Hz": _logged(circuit, d / "circuit20.csv", 20), "circuit_100Hz": _logged(circuit, d /
                                                                                                "circuit100.csv", 100),
           "jerky": d / "jerky.csv", "skidpad": d / "skid.csv", "own_track": d / "own.csv"}
    jerky.to_csv(out["jerky"])
    skid.to_csv(out["skidpad"])
    own.to_csv(out["own_track"])
    return out


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["circuit_20Hz", "circuit_100Hz", "jerky", "skidpad", "own_track"])
def test_the_full_car_stages_converge_on_the_users_laps(kind, laps, capsys):
    rc = main(["solve", "full7_knee4", "--quick", "--lap", str(laps[kind]), "--json"])
    out, err = capsys.readouterr()
    assert rc == 0, err[-3000:]
    res = json.loads(out)
    assert res["status"] == "Solve_Succeeded"
    step = res["provenance"]["step"]
    assert step["auto"] and res["options"]["dt"] == pytest.approx(step["chosen_s"])
    if step["halved_because"]:  # said in one line
        assert f"solving at {step['chosen_s'] * 1000:.4g} ms" in err
