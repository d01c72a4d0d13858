"""Stage 6: drive robots along their trajectories over a serial or UDP bridge (report chapter 5).

``protocol.py`` (the wire format, docs/protocol.md), ``transport.py`` (host-side UDP and serial
links chosen by URL), ``host.py`` (``covcli track``), ``robot_agent.py`` (the robot side: one
stdlib-only file for Python >= 3.6 that imports nothing from covcli) and ``sim.py`` (a simulated
differential-drive robot driving that same agent, ``covcli sim-robot``).
"""
