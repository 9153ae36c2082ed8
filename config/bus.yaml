# CAN bus settings (DESIGN.md §5). The wire contract itself (frames, IDs, cycle times,
# E2E data IDs) is dbc/savgs.dbc; this file only says how to reach the bus.
# Every process builds a python-can Bus from `interface`, `channel` and the options of
# that interface below; nothing else talks to the bus.

# bit/s. vcan0, udp_multicast and virtual have no bitrate (no arbitration, no wire time):
# it only sizes the bus-load budget (`savgs busload`). 1 Mbit/s keeps the 1 ms frames at
# ~47 % worst case with the 10 ms status and diagnosis frames (limit 50 %); 500 kbit/s would be ~93 %. Must equal
# dbc.busload.DEFAULT_BITRATE_BPS (a test checks it).
bitrate: 1000000

# The real target is SocketCAN on vcan0. Use udp_multicast only inside a network namespace
# that has nothing but lo (DESIGN.md §7); virtual is the in-process SIL bus.
interface: socketcan  # one of: socketcan, udp_multicast, virtual

# Classic CAN 2.0 only: all frames have DLC <= 8. Sending an FD frame is then an error,
# not a silent change of the frame format.
fd: false

# Not a python-can option: the launcher applies it with `ip link set vcan0 txqueuelen N`.
# The vcan default of 10 frames overflows (ENOBUFS) after a short stall of either process.
vcan_txqueuelen: 1000

# Options per interface, passed to can.Bus(interface=..., **options).
socketcan:
  channel: vcan0
  # Kernel echo of our own frames to our own socket: off, so the daemon never reads its
  # own command as traffic and the simulator never reads its own sensor frames.
  receive_own_messages: false
  # Loopback to *other* sockets on this host: must stay on, it is how the second process
  # sees the frames on vcan0 at all.
  local_loopback: true

# Needs the msgpack package (python-can's udp_multicast serialiser).
udp_multicast:
  # python-can's administratively scoped IPv4 default group; with hop_limit 1 and the
  # lo-only namespace, datagrams never leave the host.
  channel: 239.74.163.2
  port: 43113
  hop_limit: 1
  # python-can raises NotImplementedError if this is true on udp_multicast.
  receive_own_messages: false

virtual:
  # Any name: all virtual buses with the same channel in one process see each other.
  channel: savgs_sil
  receive_own_messages: false
  # SIL runs on a virtual clock: keep the sender's timestamp instead of wall time.
  preserve_timestamps: true
