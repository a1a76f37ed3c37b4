"""Sensor drivers for a capture node: what turns a sensor into frames on the node's clock.

``sim`` (one sensor of the simulated studio) and ``replay`` (one sensor of a recording)
play a timeline against the session's time zero; ``azure`` (Azure Kinect, or a Femto Bolt /
Mega through Orbbec's K4A wrapper, with body tracking), ``kinect2`` (Kinect v2, Windows) and
``orbbec`` (Orbbec Femto through ``pyorbbecsdk2``, depth only) read real devices and load
their SDKs only when opened; ``k4a_binding`` and ``kinect20_binding`` are the project's own
ctypes bindings of the Azure Kinect and Kinect v2 C APIs. See :mod:`capture.drivers.base`.
"""
