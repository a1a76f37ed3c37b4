"""Foot IMUs: a serial device protocol, its driver, a simulated IMU, kick detection and the
correction of the feet and ankles during kicks (``docs/imu.md``).

- ``protocol``: framing (binary with CRC, and a line-based text variant), pure bytes in/out.
- ``clock``: device time to host time.
- ``driver``: the pyserial driver (a port, a pty or ``loop://``), with reconnects.
- ``series``: one IMU's samples as arrays in SI units.
- ``sim``: an MPU-6050 on the ankle strap, driven by the true motion of a clip.
- ``pty``: a pseudo-terminal that plays a simulated IMU's bytes to the real driver.
- ``orientation``: the strapdown attitude, the clock lag and the strap's mounting.
- ``smoother``: the ankle's path from the IMU anchored by the depth skeleton.
- ``kicks``: kick detection (onset, peak, end).
- ``fusion``: the whole correction of a take.
"""
