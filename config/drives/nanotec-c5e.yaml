# Nanotec C5-E (CiA 402, cyclic synchronous torque): a profile for the `drive:` section (drive.profile names it;
# the keys you give in drive: win). What you must still supply for your arm: node_id, the encoder resolutions,
# rated_torque_mNm, torque_constant and the peak current 0x2031 (your motor's; see below).
# Written for Nanotec's "C5-E-2-09.eds" (FileVersion 1, FileRevision 1; [DeviceInfo] RevisionNumber 0x8A50000):
# Nanotec publishes it on nanotec.com (the C5-E's downloads, with its firmware) and Plug & Drive Studio writes it.
# Your drive's file is yours to give: drive.eds: <path>; without it bring-up and probe learn the dictionary over SDO.
vendor_id: 0x0000026C
product_code: 0x00000011
link_position: 0x60E4:1                       # additional position actual value, feedback #1
link_resolution: 0x60E6:1
motor_resolution: 0x608F:1
torque_scale: rated_current                   # no 0x6076: 0x6071/0x6077 are per-mille of the rated current
rated_current: 0x203B:1                       # motor rated current [mA] (I2t parameters)
# torque_constant: <N m/A>                    # your motor's kt; rated current [mA] x kt must be rated_torque_mNm
peak_current: 0x2031:0                        # max motor current [mA]: the drive applies at most this x kt; its
                                              # file's 1000 mA caps a 1 N m motor of kt 0.1 at 0.1 N m: set your
                                              # motor's (sdo: [{object: 0x2031, value: <mA>}]); bring-up checks it
                                              # allows max_torque_permille
quick_stop_option: 2
abort_connection_option: 3
torque_ramp: 0.05                             # [s] first enable: the command scaled from 0 to 1 (flexrt)
