# config/default.yaml with both encoders on the bus (drive.pdo_layout: compact_dual) and robust_dual, the robust
# two-encoder controller, on the bench (hil.controller): `flexrt hil config/two_encoder.yaml`. Everything else is default.yaml's
# (extends: mappings merge key by key, flexrt/config/extends.py).
extends: default.yaml
name: two_encoder
drive:
  pdo_layout: compact_dual      # TPDO1 as compact, TPDO2 the motor encoder 0x6064: both angles each cycle
hil: {controller: robust_dual}
