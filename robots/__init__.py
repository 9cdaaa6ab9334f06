"""Robot profiles shipped with urdfcal (TOML: robot source, base and tool frames, tolerances).

The folder is package data: ``pyproject.toml`` maps it into the wheel as ``urdfcal.robots``, so
``urdfcal.model.robot.list_profiles`` finds it in a checkout and in an installed wheel alike.
"""
