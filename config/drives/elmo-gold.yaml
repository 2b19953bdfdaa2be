# Elmo Gold (CiA 402, cyclic synchronous torque): a profile for the `drive:` section (drive.profile names it; the
# keys you give in drive: win). What you must still supply for your arm: node_id, the encoder resolutions,
# rated_torque_mNm (your motor's; see below).
# Written for Elmo's "CANeds Gold V002.eds" (FileVersion 002, FileRevision 01, 05-11-2014; [DeviceInfo]
# RevisionNumber 0x000103F6), as a DCF of a commissioned drive: Elmo publishes its EDS files with EAS (Elmo
# Application Studio) and on elmomc.com. Your drive's file is yours to give: drive.eds: <path>; without it bring-up
# and probe learn the dictionary over SDO.
vendor_id: 0x0000009A
product_code: 0x00030923
link_position: 0x20A0:0                       # auxiliary position: the Gold's 0x60E4 is not PDO-mappable
link_resolution: null                         # no 0x60E6: link_counts_per_rev is taken as configured
motor_resolution: 0x608F:1                    # position encoder resolution (increments / motor revolutions)
torque_scale: rated_torque                    # per-mille of 0x6076, which ships as 0: set your motor's rated
                                              # torque in Elmo's tool, or sdo: [{object: 0x6076, value: <mN m>}]
quick_stop_option: 2
abort_connection_option: 3
torque_ramp: 0.05                             # [s] first enable: the command scaled from 0 to 1 (flexrt)
