"""Test-session set-up.

``import quadsmc_gym`` chooses MuJoCo's headless GL backend (``MUJOCO_GL=egl`` when there is no
display) and MuJoCo reads that variable once, when it is first imported. Importing the package
here, before any test module imports ``mujoco`` directly, makes the rendering tests independent
of the order in which test files run.
"""

import quadsmc_gym  # noqa: F401
