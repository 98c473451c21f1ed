"""The simulator link: cuelab's end of the UDP protocol to the simulator (docs/bridge-udp.md).

The datagram layouts and codec (``protocol``), a loopback socket with receive time stamps
(``udp``), arrival statistics (``statistics``), the bridge's settings (``config``) and the
bridge itself (``bridge``). May import ``mca_runtime.mca``, ``motion`` and ``exceptions``.
"""
