"""A simulated differential-drive robot that drives the real robot agent (``covcli sim-robot``).

:class:`SimRobot` stands in for both the motors and the pose source of
``covcli.track.robot_agent.Agent``: motor values in [-1, 1] become wheel-speed targets
(``max_wheel_speed`` at 1.0), reached under an acceleration limit, optionally after a command
``latency``; the pose integrates the wheel speeds exactly (unicycle, sub-steps of 2 ms) and is
read back with optional Gaussian ``noise``. Its clock is the agent's mission clock (monotonic
time times ``speedup``), so a mission can run faster than real time while every speed, limit and
latency keeps its meaning in mission seconds. The watchdog stays in real time.
"""

from __future__ import annotations

import math
import random
import time
from collections import deque

from covcli.track import robot_agent as agent_module

SUBSTEP = 0.002  # s of mission time per integration step


class SimRobot(agent_module.Motors):
    def __init__(self, wheel_base=0.12, max_wheel_speed=0.3, max_accel=2.0, latency=0.0, noise=0.0,
                 heading_noise_deg=None, speedup=1.0, seed=0):  # fmt: skip
        self.wheel_base = wheel_base
        self.max_wheel_speed = max_wheel_speed
        self.max_accel = max_accel
        self.latency = latency
        self.noise = noise
        self.heading_noise = (
            math.radians(heading_noise_deg) if heading_noise_deg is not None else 2.0 * noise
        )  # rad: 1 cm -> 1.1 deg
        self.speedup = speedup
        self.rng = random.Random(seed)
        self.x = self.y = self.h = 0.0
        self.wheels_now = [0.0, 0.0]  # left, right (m/s)
        self.target = (0.0, 0.0)
        self.pending: deque = deque()  # (mission time it takes effect, left, right)
        self.t = self.clock()
        self.stopped_at = None  # wall time of the last stop() call (for watchdog tests)

    def clock(self) -> float:
        return time.monotonic() * self.speedup

    # -- motors
    def set_motors(self, left, right):
        self.advance()
        left = max(-1.0, min(1.0, float(left))) * self.max_wheel_speed
        right = max(-1.0, min(1.0, float(right))) * self.max_wheel_speed
        if self.latency > 0:
            self.pending.append((self.t + self.latency, left, right))
        else:
            self.target = (left, right)

    def stop(self):
        self.advance()
        self.pending.clear()
        self.target = (0.0, 0.0)
        self.stopped_at = time.monotonic()

    # -- pose source
    def reset(self, pose):
        self.advance()
        self.x, self.y, self.h = pose

    def wheels(self, left, right):
        pass  # the simulator measures its own wheels

    def read(self):
        self.advance()
        if self.noise <= 0:
            return self.x, self.y, self.h
        g = self.rng.gauss
        return self.x + g(0.0, self.noise), self.y + g(0.0, self.noise), self.h + g(0.0, self.heading_noise)

    @property
    def moving(self) -> bool:
        return any(abs(w) > 1e-9 for w in self.wheels_now)

    def advance(self):
        """Integrate from the last call to now."""
        now = self.clock()
        while self.t < now:
            dt = min(SUBSTEP, now - self.t)
            while self.pending and self.pending[0][0] <= self.t:
                _, left, right = self.pending.popleft()
                self.target = (left, right)
            step = self.max_accel * dt
            for i in (0, 1):
                d = self.target[i] - self.wheels_now[i]
                self.wheels_now[i] += max(-step, min(step, d))
            v = (self.wheels_now[0] + self.wheels_now[1]) / 2.0
            w = (self.wheels_now[1] - self.wheels_now[0]) / self.wheel_base
            self.x += v * dt * math.cos(self.h + w * dt / 2.0)
            self.y += v * dt * math.sin(self.h + w * dt / 2.0)
            self.h += w * dt
            self.t += dt


def sim_agent(link, robot=None, speedup=1.0, noise=0.0, latency=0.0, max_wheel_speed=0.3, max_accel=2.0,
              wheel_base=0.12, watchdog=0.5, control_rate=20.0, seed=0, version=None, log=None, key=b""):  # fmt: skip
    """The robot agent of ``robot_agent.py`` wired to a :class:`SimRobot` (motors and pose)."""
    sim = SimRobot(wheel_base=wheel_base, max_wheel_speed=max_wheel_speed, max_accel=max_accel, latency=latency,
                   noise=noise, speedup=speedup, seed=seed)  # fmt: skip
    controller = agent_module.TrackingController(wheel_base=wheel_base, max_wheel_speed=max_wheel_speed)
    agent = agent_module.Agent(link, sim, sim, robot=robot, controller=controller, control_rate=control_rate,
                               watchdog=watchdog, speedup=speedup, log=log, key=key,
                               version=agent_module.PROTOCOL_VERSION if version is None else version)  # fmt: skip
    return agent, sim
