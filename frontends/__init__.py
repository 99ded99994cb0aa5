"""Frontends that subscribe to the engine's ticks (terminal monitor, stage view, 3D view).

They ship in the same wheel as ``pyengine``; their rendering dependencies are optional extras
(``duet[monitor]``, ``duet[stage]``, ``duet[view3d]``).
"""
