"""The ECU's diagnostic interface: a UDS server (ISO 14229-1) over ISO-TP (ISO 15765-2), off the RT loop.

``config`` (the ``diagnostics`` section of config/daemon.yaml), ``handoff`` (the single-slot,
lock-free exchange between the RT loop and the server), ``dtc`` (diagnostic trouble codes from
the causes of DEGRADED/SAFE, ISO 14229 status bits, atomic memory), ``calibration`` (values a
tester may write, applied at a cycle boundary), ``security`` (seed/key), ``dids`` (data
identifiers), ``server`` (request -> response dispatch) and ``host`` (ISO-TP transport, thread
or child process).
"""
