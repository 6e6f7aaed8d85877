"""sim_vehicle: a PX4-compatible kinematic multicopter that speaks MAVLink 2 on UDP and serves
a bird's-eye camera over the soil map of :mod:`uav_soil.world`.

Layers, each usable alone: :mod:`~sim_vehicle.dynamics` (pure kinematics),
:mod:`~sim_vehicle.autopilot` (modes, commands, failsafes), :mod:`~sim_vehicle.endpoint`
(sans-IO MAVLink codec), :mod:`~sim_vehicle.camera`, and the asyncio shell
:mod:`~sim_vehicle.shell`. Run it with ``sim-vehicle`` or ``python -m sim_vehicle``.
"""

__all__ = ["__version__"]

__version__ = "0.1.0"
