# drystone run --config config/run/heap-socketcan.yaml
# The real machine: HEAP-like excavator on SocketCAN can0 (hal/dbc/heap.dbc), the paper's site.
machine_urdf: ../machine/heap.urdf
dbc: ../../hal/dbc/heap.dbc
site: ../sites/paper-wall.yaml
can: socketcan:can0
mode: autonomous
event_log: events.jsonl
machine_timeout_s: 2.0
