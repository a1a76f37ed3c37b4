"""Sensor drivers for a capture node: what turns a sensor into frames on the node's clock.

``sim`` (one sensor of the simulated studio) and ``replay`` (one sensor of a recording)
play a timeline against the session's time zero; ``kinect2`` (Kinect v2 through
``pykinect2``, Windows) and ``orbbec`` (Orbbec Femto through ``pyorbbecsdk2``) read real
devices and import their SDKs only when opened. See :mod:`capture.drivers.base`.
"""
