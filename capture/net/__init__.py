"""The studio network: one capture node per sensor PC, and the server that fuses them.

- :mod:`capture.net.wire`: the versioned message format (``docs/network.md``);
- :mod:`capture.net.clock`: each node's clock offset, estimated from ping exchanges;
- :mod:`capture.net.studio_file`: the networked studio file (layout, server, nodes, keys);
- :mod:`capture.net.keys`: CURVE key pairs (``dojo studio keys``) and the ZAP handler;
- :mod:`capture.net.node`: the program on each sensor PC;
- :mod:`capture.net.server`: :class:`~capture.net.server.NetworkStudio`, the server side, a
  :class:`~capture.source.SensorSource`;
- :mod:`capture.net.live_fusion`: sync and fusion frame by frame as frames arrive.
"""
