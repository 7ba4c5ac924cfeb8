# vsis-hil HIL preset: the servo emulators in their own process, exactly where a real servo box
# sits on the bus; controller, plant, stick, crew stations (and, in lock-step, the clock) on one
# real-time executive in the bench process. Same scenario as the default (4000 m, 110 m/s TAS,
# CAP 0.9, zeta_q 0.5, FULL, 60 s), in real time over SocketCAN vcan0/vcan1:
#
#   vsis-hil node servo --config hil        # the servo box (or connect a real one)
#   vsis-hil bench --config hil             # everything else, until the scenario ends
#
# -i/-c override the buses (udp_multicast inside a private network namespace, a CAN adapter).
buses:
  fbw: {interface: socketcan, channel: vcan0}
  sim: {interface: socketcan, channel: vcan1}
condition:
  alt_m: 4000.0
  tas_m_s: 110.0
control:
  settings:
    cap: 0.9
    zeta_q: 0.5
scenario:
  duration_s: 60.0
  model: FULL
  stick:
    source: pilot
    pitch:
      crossover_rad_s: 2.0
deployment:
  mode: realtime
  placement: executive
  external: [servo]
  # only what the servo box (or a monitor of its messages) reads goes on the wire; the sensor
  # frames the controller alone reads stay in the bench process and its log
  bus_publish: receivers
