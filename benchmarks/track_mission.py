"""Tracking error of a whole mission: the arena at 0.4 m, four robots, four simulated agents.

Usage: ``.venv/bin/python benchmarks/track_mission.py [SPEEDUP] [NOISE_M] [LATENCY_S]``
(defaults 1, 0, 0: real time, about 135 s). Prints, per robot, the RMS and max tracking error the
robot measured at every control step and the host's view from the reported poses.
"""

from __future__ import annotations

import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from covcli.divide import divide  # noqa: E402
from covcli.maps import load_map  # noqa: E402
from covcli.movemap import movement_map  # noqa: E402
from covcli.plan import plan  # noqa: E402
from covcli.track import robot_agent  # noqa: E402
from covcli.track.host import Host  # noqa: E402
from covcli.track.sim import sim_agent  # noqa: E402
from covcli.trajectory import trajectory  # noqa: E402


def main(speedup=1.0, noise=0.0, latency=0.0) -> None:
    arena = load_map(ROOT / "maps" / "jetbot-arena.yaml")
    mm = movement_map(arena, cell_size=0.4)
    starts = list(arena.start_sets["good"]) + [(-2.5, 1.0, 180.0)]
    traj = trajectory(plan(divide(mm, starts), planner="greedy"), max_turn_rate=90.0)
    agents, urls = [], {}
    for i in range(len(starts)):
        link = robot_agent.UdpLink("127.0.0.1", 0)
        agent, _ = sim_agent(link, speedup=speedup, noise=noise, latency=latency, seed=i)
        limit = traj.makespan / speedup + 60
        threading.Thread(target=agent.run, kwargs={"deadline": time.monotonic() + limit}, daemon=True).start()
        agents.append(agent)
        urls[i] = f"udp://127.0.0.1:{link.address[1]}"
    t0 = time.monotonic()
    result = Host(traj, urls, link_timeout=2.0).run()
    print(f"speedup {speedup:g}, noise {noise:g} m, latency {latency:g} s: {result.reason}; "
          f"{time.monotonic() - t0:.1f} s wall for a {traj.makespan:.1f} s mission")  # fmt: skip
    for r in result.robots:
        print(f"  robot {r.index}: {r.state}, {r.knots} knots, RMS {100 * r.rms_error:.2f} cm, max "
              f"{100 * r.max_error:.2f} cm (host, {r.samples} poses: RMS {100 * r.host_rms_error:.2f}, "
              f"max {100 * r.host_max_error:.2f})")  # fmt: skip
    for agent in agents:
        agent.running = False


if __name__ == "__main__":
    main(*(float(a) for a in sys.argv[1:4]))
