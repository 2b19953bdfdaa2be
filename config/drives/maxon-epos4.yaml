# maxon EPOS4 (CiA 402, cyclic synchronous torque): a profile for the `drive:` section (drive.profile names it;
# the keys you give in drive: win). What you must still supply for your arm: node_id, the encoder resolutions
# (link_counts_per_rev, motor_counts_per_rev), rated_torque_mNm (your motor's; see below).
# Written for maxon's EDS of the EPOS4 Module 50/5 (FileVersion 2, FileRevision 0, 05-04-2021; [DeviceInfo]
# RevisionNumber 0x01700000): maxon publishes it with EPOS Studio and in the EPOS4 firmware package on maxon.com.
# Your drive's file is yours to give: drive.eds: <path>; without it bring-up and probe learn the dictionary over SDO.
vendor_id: 0x000000FB                         # [DeviceInfo] VendorNumber
product_code: 0x61500000                      # [DeviceInfo] ProductNumber
link_position: 0x60E4:1                       # additional position actual value, sensor 1 (2, 3: other inputs)
link_resolution: null                         # no 0x60E6: link_counts_per_rev is taken as configured
motor_resolution: null                        # no 0x608F: motor_counts_per_rev is taken as configured
torque_scale: rated_torque                    # 0x6071/0x6077 in per-mille of 0x6076, which ships as 0: set your
                                              # motor's rated torque in maxon's tool, or here with
                                              # sdo: [{object: 0x6076, value: <mN m>}]
quick_stop_option: 2                          # 0x605A: quick stop ramp, then switch on disabled
abort_connection_option: 3                    # 0x6007: quick stop on a communication loss
torque_ramp: 0.05                             # [s] first enable: the command scaled from 0 to 1 (flexrt)
