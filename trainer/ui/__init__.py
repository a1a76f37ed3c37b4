"""The training program's window: one screen per mode, each drawn from a read-only snapshot.

This package is the only one that imports pygame, and only its drawing modules do:
``trainer.ui.snapshots`` and ``trainer.ui.keys`` are plain data, so the session engine
imports them without pulling in a window system.
"""
