"""The bridge between the simulator (:mod:`hvac_gym`) and the library (:mod:`sb3_offline`).

The only part of ``hvac_gym`` that imports ``sb3_offline``: the thesis's datasets (:mod:`.datasets`) and the
``hvac-<zone>-<controller>-<year>-v0`` registry ids (:mod:`.registry`, registered through the
``sb3_offline.datasets`` entry point of ``setup.cfg``).
"""
