"""MAVLink message table generated from pymavlink's ardupilotmega dialect: DO NOT EDIT.

Regenerate with `python tools/gen_layouts.py`. MESSAGES entries: (msg_id, name, crc_extra,
base_len, full_len, fields); fields in wire order as (name, numpy dtype, count); base_len is
the payload length without MAVLink 2 extension fields, full_len with them.
"""

PYMAVLINK_VERSION = "2.4.50"
DIALECT = "ardupilotmega"

# One 'msg id name crc_extra base_len full_len' line per message, then one
# 'field dtype count' line per field in wire order.
_TABLE = """
msg 0 HEARTBEAT 50 9 9
  custom_mode <u4 1
  type u1 1
  autopilot u1 1
  base_mode u1 1
  system_status u1 1
  mavlink_version u1 1
msg 1 SYS_STATUS 124 31 43
  onboard_control_sensors_present <u4 1
  onboard_control_sensors_enabled <u4 1
  onboard_control_sensors_health <u4 1
  load <u2 1
  voltage_battery <u2 1
  current_battery <i2 1
  drop_rate_comm <u2 1
  errors_comm <u2 1
  errors_count1 <u2 1
  errors_count2 <u2 1
  errors_count3 <u2 1
  errors_count4 <u2 1
  battery_remaining i1 1
  onboard_control_sensors_present_extended <u4 1
  onboard_control_sensors_enabled_extended <u4 1
  onboard_control_sensors_health_extended <u4 1
msg 2 SYSTEM_TIME 137 12 12
  time_unix_usec <u8 1
  time_boot_ms <u4 1
msg 4 PING 237 14 14
  time_usec <u8 1
  seq <u4 1
  target_system u1 1
  target_component u1 1
msg 5 CHANGE_OPERATOR_CONTROL 217 28 28
  target_system u1 1
  control_request u1 1
  version u1 1
  passkey S25 1
msg 6 CHANGE_OPERATOR_CONTROL_ACK 104 3 3
  gcs_system_id u1 1
  control_request u1 1
  ack u1 1
msg 7 AUTH_KEY 119 32 32
  key S32 1
msg 11 SET_MODE 89 6 6
  custom_mode <u4 1
  target_system u1 1
  base_mode u1 1
msg 20 PARAM_REQUEST_READ 214 20 20
  param_index <i2 1
  target_system u1 1
  target_component u1 1
  param_id S16 1
msg 21 PARAM_REQUEST_LIST 159 2 2
  target_system u1 1
  target_component u1 1
msg 22 PARAM_VALUE 220 25 25
  param_value <f4 1
  param_count <u2 1
  param_index <u2 1
  param_id S16 1
  param_type u1 1
msg 23 PARAM_SET 168 23 23
  param_value <f4 1
  target_system u1 1
  target_component u1 1
  param_id S16 1
  param_type u1 1
msg 24 GPS_RAW_INT 24 30 52
  time_usec <u8 1
  lat <i4 1
  lon <i4 1
  alt <i4 1
  eph <u2 1
  epv <u2 1
  vel <u2 1
  cog <u2 1
  fix_type u1 1
  satellites_visible u1 1
  alt_ellipsoid <i4 1
  h_acc <u4 1
  v_acc <u4 1
  vel_acc <u4 1
  hdg_acc <u4 1
  yaw <u2 1
msg 25 GPS_STATUS 23 101 101
  satellites_visible u1 1
  satellite_prn u1 20
  satellite_used u1 20
  satellite_elevation u1 20
  satellite_azimuth u1 20
  satellite_snr u1 20
msg 26 SCALED_IMU 170 22 24
  time_boot_ms <u4 1
  xacc <i2 1
  yacc <i2 1
  zacc <i2 1
  xgyro <i2 1
  ygyro <i2 1
  zgyro <i2 1
  xmag <i2 1
  ymag <i2 1
  zmag <i2 1
  temperature <i2 1
msg 27 RAW_IMU 144 26 29
  time_usec <u8 1
  xacc <i2 1
  yacc <i2 1
  zacc <i2 1
  xgyro <i2 1
  ygyro <i2 1
  zgyro <i2 1
  xmag <i2 1
  ymag <i2 1
  zmag <i2 1
  id u1 1
  temperature <i2 1
msg 28 RAW_PRESSURE 67 16 16
  time_usec <u8 1
  press_abs <i2 1
  press_diff1 <i2 1
  press_diff2 <i2 1
  temperature <i2 1
msg 29 SCALED_PRESSURE 115 14 16
  time_boot_ms <u4 1
  press_abs <f4 1
  press_diff <f4 1
  temperature <i2 1
  temperature_press_diff <i2 1
msg 30 ATTITUDE 39 28 28
  time_boot_ms <u4 1
  roll <f4 1
  pitch <f4 1
  yaw <f4 1
  rollspeed <f4 1
  pitchspeed <f4 1
  yawspeed <f4 1
msg 31 ATTITUDE_QUATERNION 246 32 48
  time_boot_ms <u4 1
  q1 <f4 1
  q2 <f4 1
  q3 <f4 1
  q4 <f4 1
  rollspeed <f4 1
  pitchspeed <f4 1
  yawspeed <f4 1
  repr_offset_q <f4 4
msg 32 LOCAL_POSITION_NED 185 28 28
  time_boot_ms <u4 1
  x <f4 1
  y <f4 1
  z <f4 1
  vx <f4 1
  vy <f4 1
  vz <f4 1
msg 33 GLOBAL_POSITION_INT 104 28 28
  time_boot_ms <u4 1
  lat <i4 1
  lon <i4 1
  alt <i4 1
  relative_alt <i4 1
  vx <i2 1
  vy <i2 1
  vz <i2 1
  hdg <u2 1
msg 34 RC_CHANNELS_SCALED 237 22 22
  time_boot_ms <u4 1
  chan1_scaled <i2 1
  chan2_scaled <i2 1
  chan3_scaled <i2 1
  chan4_scaled <i2 1
  chan5_scaled <i2 1
  chan6_scaled <i2 1
  chan7_scaled <i2 1
  chan8_scaled <i2 1
  port u1 1
  rssi u1 1
msg 35 RC_CHANNELS_RAW 244 22 22
  time_boot_ms <u4 1
  chan1_raw <u2 1
  chan2_raw <u2 1
  chan3_raw <u2 1
  chan4_raw <u2 1
  chan5_raw <u2 1
  chan6_raw <u2 1
  chan7_raw <u2 1
  chan8_raw <u2 1
  port u1 1
  rssi u1 1
msg 36 SERVO_OUTPUT_RAW 222 21 37
  time_usec <u4 1
  servo1_raw <u2 1
  servo2_raw <u2 1
  servo3_raw <u2 1
  servo4_raw <u2 1
  servo5_raw <u2 1
  servo6_raw <u2 1
  servo7_raw <u2 1
  servo8_raw <u2 1
  port u1 1
  servo9_raw <u2 1
  servo10_raw <u2 1
  servo11_raw <u2 1
  servo12_raw <u2 1
  servo13_raw <u2 1
  servo14_raw <u2 1
  servo15_raw <u2 1
  servo16_raw <u2 1
msg 37 MISSION_REQUEST_PARTIAL_LIST 212 6 7
  start_index <i2 1
  end_index <i2 1
  target_system u1 1
  target_component u1 1
  mission_type u1 1
msg 38 MISSION_WRITE_PARTIAL_LIST 9 6 7
  start_index <i2 1
  end_index <i2 1
  target_system u1 1
  target_component u1 1
  mission_type u1 1
msg 39 MISSION_ITEM 254 37 38
  param1 <f4 1
  param2 <f4 1
  param3 <f4 1
  param4 <f4 1
  x <f4 1
  y <f4 1
  z <f4 1
  seq <u2 1
  command <u2 1
  target_system u1 1
  target_component u1 1
  frame u1 1
  current u1 1
  autocontinue u1 1
  mission_type u1 1
msg 40 MISSION_REQUEST 230 4 5
  seq <u2 1
  target_system u1 1
  target_component u1 1
  mission_type u1 1
msg 41 MISSION_SET_CURRENT 28 4 4
  seq <u2 1
  target_system u1 1
  target_component u1 1
msg 42 MISSION_CURRENT 28 2 6
  seq <u2 1
  total <u2 1
  mission_state u1 1
  mission_mode u1 1
msg 43 MISSION_REQUEST_LIST 132 2 3
  target_system u1 1
  target_component u1 1
  mission_type u1 1
msg 44 MISSION_COUNT 221 4 5
  count <u2 1
  target_system u1 1
  target_component u1 1
  mission_type u1 1
msg 45 MISSION_CLEAR_ALL 232 2 3
  target_system u1 1
  target_component u1 1
  mission_type u1 1
msg 46 MISSION_ITEM_REACHED 11 2 2
  seq <u2 1
msg 47 MISSION_ACK 153 3 4
  target_system u1 1
  target_component u1 1
  type u1 1
  mission_type u1 1
msg 48 SET_GPS_GLOBAL_ORIGIN 41 13 21
  latitude <i4 1
  longitude <i4 1
  altitude <i4 1
  target_system u1 1
  time_usec <u8 1
msg 49 GPS_GLOBAL_ORIGIN 39 12 20
  latitude <i4 1
  longitude <i4 1
  altitude <i4 1
  time_usec <u8 1
msg 50 PARAM_MAP_RC 78 37 37
  param_value0 <f4 1
  scale <f4 1
  param_value_min <f4 1
  param_value_max <f4 1
  param_index <i2 1
  target_system u1 1
  target_component u1 1
  param_id S16 1
  parameter_rc_channel_index u1 1
msg 51 MISSION_REQUEST_INT 196 4 5
  seq <u2 1
  target_system u1 1
  target_component u1 1
  mission_type u1 1
msg 54 SAFETY_SET_ALLOWED_AREA 15 27 27
  p1x <f4 1
  p1y <f4 1
  p1z <f4 1
  p2x <f4 1
  p2y <f4 1
  p2z <f4 1
  target_system u1 1
  target_component u1 1
  frame u1 1
msg 55 SAFETY_ALLOWED_AREA 3 25 25
  p1x <f4 1
  p1y <f4 1
  p1z <f4 1
  p2x <f4 1
  p2y <f4 1
  p2z <f4 1
  frame u1 1
msg 61 ATTITUDE_QUATERNION_COV 167 72 72
  time_usec <u8 1
  q <f4 4
  rollspeed <f4 1
  pitchspeed <f4 1
  yawspeed <f4 1
  covariance <f4 9
msg 62 NAV_CONTROLLER_OUTPUT 183 26 26
  nav_roll <f4 1
  nav_pitch <f4 1
  alt_error <f4 1
  aspd_error <f4 1
  xtrack_error <f4 1
  nav_bearing <i2 1
  target_bearing <i2 1
  wp_dist <u2 1
msg 63 GLOBAL_POSITION_INT_COV 119 181 181
  time_usec <u8 1
  lat <i4 1
  lon <i4 1
  alt <i4 1
  relative_alt <i4 1
  vx <f4 1
  vy <f4 1
  vz <f4 1
  covariance <f4 36
  estimator_type u1 1
msg 64 LOCAL_POSITION_NED_COV 191 225 225
  time_usec <u8 1
  x <f4 1
  y <f4 1
  z <f4 1
  vx <f4 1
  vy <f4 1
  vz <f4 1
  ax <f4 1
  ay <f4 1
  az <f4 1
  covariance <f4 45
  estimator_type u1 1
msg 65 RC_CHANNELS 118 42 42
  time_boot_ms <u4 1
  chan1_raw <u2 1
  chan2_raw <u2 1
  chan3_raw <u2 1
  chan4_raw <u2 1
  chan5_raw <u2 1
  chan6_raw <u2 1
  chan7_raw <u2 1
  chan8_raw <u2 1
  chan9_raw <u2 1
  chan10_raw <u2 1
  chan11_raw <u2 1
  chan12_raw <u2 1
  chan13_raw <u2 1
  chan14_raw <u2 1
  chan15_raw <u2 1
  chan16_raw <u2 1
  chan17_raw <u2 1
  chan18_raw <u2 1
  chancount u1 1
  rssi u1 1
msg 66 REQUEST_DATA_STREAM 148 6 6
  req_message_rate <u2 1
  target_system u1 1
  target_component u1 1
  req_stream_id u1 1
  start_stop u1 1
msg 67 DATA_STREAM 21 4 4
  message_rate <u2 1
  stream_id u1 1
  on_off u1 1
msg 69 MANUAL_CONTROL 243 11 30
  x <i2 1
  y <i2 1
  z <i2 1
  r <i2 1
  buttons <u2 1
  target u1 1
  buttons2 <u2 1
  enabled_extensions u1 1
  s <i2 1
  t <i2 1
  aux1 <i2 1
  aux2 <i2 1
  aux3 <i2 1
  aux4 <i2 1
  aux5 <i2 1
  aux6 <i2 1
msg 70 RC_CHANNELS_OVERRIDE 124 18 38
  chan1_raw <u2 1
  chan2_raw <u2 1
  chan3_raw <u2 1
  chan4_raw <u2 1
  chan5_raw <u2 1
  chan6_raw <u2 1
  chan7_raw <u2 1
  chan8_raw <u2 1
  target_system u1 1
  target_component u1 1
  chan9_raw <u2 1
  chan10_raw <u2 1
  chan11_raw <u2 1
  chan12_raw <u2 1
  chan13_raw <u2 1
  chan14_raw <u2 1
  chan15_raw <u2 1
  chan16_raw <u2 1
  chan17_raw <u2 1
  chan18_raw <u2 1
msg 73 MISSION_ITEM_INT 38 37 38
  param1 <f4 1
  param2 <f4 1
  param3 <f4 1
  param4 <f4 1
  x <i4 1
  y <i4 1
  z <f4 1
  seq <u2 1
  command <u2 1
  target_system u1 1
  target_component u1 1
  frame u1 1
  current u1 1
  autocontinue u1 1
  mission_type u1 1
msg 74 VFR_HUD 20 20 20
  airspeed <f4 1
  groundspeed <f4 1
  alt <f4 1
  climb <f4 1
  heading <i2 1
  throttle <u2 1
msg 75 COMMAND_INT 158 35 35
  param1 <f4 1
  param2 <f4 1
  param3 <f4 1
  param4 <f4 1
  x <i4 1
  y <i4 1
  z <f4 1
  command <u2 1
  target_system u1 1
  target_component u1 1
  frame u1 1
  current u1 1
  autocontinue u1 1
msg 76 COMMAND_LONG 152 33 33
  param1 <f4 1
  param2 <f4 1
  param3 <f4 1
  param4 <f4 1
  param5 <f4 1
  param6 <f4 1
  param7 <f4 1
  command <u2 1
  target_system u1 1
  target_component u1 1
  confirmation u1 1
msg 77 COMMAND_ACK 143 3 10
  command <u2 1
  result u1 1
  progress u1 1
  result_param2 <i4 1
  target_system u1 1
  target_component u1 1
msg 81 MANUAL_SETPOINT 106 22 22
  time_boot_ms <u4 1
  roll <f4 1
  pitch <f4 1
  yaw <f4 1
  thrust <f4 1
  mode_switch u1 1
  manual_override_switch u1 1
msg 82 SET_ATTITUDE_TARGET 49 39 39
  time_boot_ms <u4 1
  q <f4 4
  body_roll_rate <f4 1
  body_pitch_rate <f4 1
  body_yaw_rate <f4 1
  thrust <f4 1
  target_system u1 1
  target_component u1 1
  type_mask u1 1
msg 83 ATTITUDE_TARGET 22 37 37
  time_boot_ms <u4 1
  q <f4 4
  body_roll_rate <f4 1
  body_pitch_rate <f4 1
  body_yaw_rate <f4 1
  thrust <f4 1
  type_mask u1 1
msg 84 SET_POSITION_TARGET_LOCAL_NED 143 53 53
  time_boot_ms <u4 1
  x <f4 1
  y <f4 1
  z <f4 1
  vx <f4 1
  vy <f4 1
  vz <f4 1
  afx <f4 1
  afy <f4 1
  afz <f4 1
  yaw <f4 1
  yaw_rate <f4 1
  type_mask <u2 1
  target_system u1 1
  target_component u1 1
  coordinate_frame u1 1
msg 85 POSITION_TARGET_LOCAL_NED 140 51 51
  time_boot_ms <u4 1
  x <f4 1
  y <f4 1
  z <f4 1
  vx <f4 1
  vy <f4 1
  vz <f4 1
  afx <f4 1
  afy <f4 1
  afz <f4 1
  yaw <f4 1
  yaw_rate <f4 1
  type_mask <u2 1
  coordinate_frame u1 1
msg 86 SET_POSITION_TARGET_GLOBAL_INT 5 53 53
  time_boot_ms <u4 1
  lat_int <i4 1
  lon_int <i4 1
  alt <f4 1
  vx <f4 1
  vy <f4 1
  vz <f4 1
  afx <f4 1
  afy <f4 1
  afz <f4 1
  yaw <f4 1
  yaw_rate <f4 1
  type_mask <u2 1
  target_system u1 1
  target_component u1 1
  coordinate_frame u1 1
msg 87 POSITION_TARGET_GLOBAL_INT 150 51 51
  time_boot_ms <u4 1
  lat_int <i4 1
  lon_int <i4 1
  alt <f4 1
  vx <f4 1
  vy <f4 1
  vz <f4 1
  afx <f4 1
  afy <f4 1
  afz <f4 1
  yaw <f4 1
  yaw_rate <f4 1
  type_mask <u2 1
  coordinate_frame u1 1
msg 89 LOCAL_POSITION_NED_SYSTEM_GLOBAL_OFFSET 231 28 28
  time_boot_ms <u4 1
  x <f4 1
  y <f4 1
  z <f4 1
  roll <f4 1
  pitch <f4 1
  yaw <f4 1
msg 90 HIL_STATE 183 56 56
  time_usec <u8 1
  roll <f4 1
  pitch <f4 1
  yaw <f4 1
  rollspeed <f4 1
  pitchspeed <f4 1
  yawspeed <f4 1
  lat <i4 1
  lon <i4 1
  alt <i4 1
  vx <i2 1
  vy <i2 1
  vz <i2 1
  xacc <i2 1
  yacc <i2 1
  zacc <i2 1
msg 91 HIL_CONTROLS 63 42 42
  time_usec <u8 1
  roll_ailerons <f4 1
  pitch_elevator <f4 1
  yaw_rudder <f4 1
  throttle <f4 1
  aux1 <f4 1
  aux2 <f4 1
  aux3 <f4 1
  aux4 <f4 1
  mode u1 1
  nav_mode u1 1
msg 92 HIL_RC_INPUTS_RAW 54 33 33
  time_usec <u8 1
  chan1_raw <u2 1
  chan2_raw <u2 1
  chan3_raw <u2 1
  chan4_raw <u2 1
  chan5_raw <u2 1
  chan6_raw <u2 1
  chan7_raw <u2 1
  chan8_raw <u2 1
  chan9_raw <u2 1
  chan10_raw <u2 1
  chan11_raw <u2 1
  chan12_raw <u2 1
  rssi u1 1
msg 93 HIL_ACTUATOR_CONTROLS 47 81 81
  time_usec <u8 1
  flags <u8 1
  controls <f4 16
  mode u1 1
msg 100 OPTICAL_FLOW 175 26 34
  time_usec <u8 1
  flow_comp_m_x <f4 1
  flow_comp_m_y <f4 1
  ground_distance <f4 1
  flow_x <i2 1
  flow_y <i2 1
  sensor_id u1 1
  quality u1 1
  flow_rate_x <f4 1
  flow_rate_y <f4 1
msg 101 GLOBAL_VISION_POSITION_ESTIMATE 102 32 117
  usec <u8 1
  x <f4 1
  y <f4 1
  z <f4 1
  roll <f4 1
  pitch <f4 1
  yaw <f4 1
  covariance <f4 21
  reset_counter u1 1
msg 102 VISION_POSITION_ESTIMATE 158 32 117
  usec <u8 1
  x <f4 1
  y <f4 1
  z <f4 1
  roll <f4 1
  pitch <f4 1
  yaw <f4 1
  covariance <f4 21
  reset_counter u1 1
msg 103 VISION_SPEED_ESTIMATE 208 20 57
  usec <u8 1
  x <f4 1
  y <f4 1
  z <f4 1
  covariance <f4 9
  reset_counter u1 1
msg 104 VICON_POSITION_ESTIMATE 56 32 116
  usec <u8 1
  x <f4 1
  y <f4 1
  z <f4 1
  roll <f4 1
  pitch <f4 1
  yaw <f4 1
  covariance <f4 21
msg 105 HIGHRES_IMU 93 62 63
  time_usec <u8 1
  xacc <f4 1
  yacc <f4 1
  zacc <f4 1
  xgyro <f4 1
  ygyro <f4 1
  zgyro <f4 1
  xmag <f4 1
  ymag <f4 1
  zmag <f4 1
  abs_pressure <f4 1
  diff_pressure <f4 1
  pressure_alt <f4 1
  temperature <f4 1
  fields_updated <u2 1
  id u1 1
msg 106 OPTICAL_FLOW_RAD 138 44 44
  time_usec <u8 1
  integration_time_us <u4 1
  integrated_x <f4 1
  integrated_y <f4 1
  integrated_xgyro <f4 1
  integrated_ygyro <f4 1
  integrated_zgyro <f4 1
  time_delta_distance_us <u4 1
  distance <f4 1
  temperature <i2 1
  sensor_id u1 1
  quality u1 1
msg 107 HIL_SENSOR 108 64 65
  time_usec <u8 1
  xacc <f4 1
  yacc <f4 1
  zacc <f4 1
  xgyro <f4 1
  ygyro <f4 1
  zgyro <f4 1
  xmag <f4 1
  ymag <f4 1
  zmag <f4 1
  abs_pressure <f4 1
  diff_pressure <f4 1
  pressure_alt <f4 1
  temperature <f4 1
  fields_updated <u4 1
  id u1 1
msg 108 SIM_STATE 32 84 92
  q1 <f4 1
  q2 <f4 1
  q3 <f4 1
  q4 <f4 1
  roll <f4 1
  pitch <f4 1
  yaw <f4 1
  xacc <f4 1
  yacc <f4 1
  zacc <f4 1
  xgyro <f4 1
  ygyro <f4 1
  zgyro <f4 1
  lat <f4 1
  lon <f4 1
  alt <f4 1
  std_dev_horz <f4 1
  std_dev_vert <f4 1
  vn <f4 1
  ve <f4 1
  vd <f4 1
  lat_int <i4 1
  lon_int <i4 1
msg 109 RADIO_STATUS 185 9 9
  rxerrors <u2 1
  fixed <u2 1
  rssi u1 1
  remrssi u1 1
  txbuf u1 1
  noise u1 1
  remnoise u1 1
msg 110 FILE_TRANSFER_PROTOCOL 84 254 254
  target_network u1 1
  target_system u1 1
  target_component u1 1
  payload u1 251
msg 111 TIMESYNC 34 16 16
  tc1 <i8 1
  ts1 <i8 1
msg 112 CAMERA_TRIGGER 174 12 12
  time_usec <u8 1
  seq <u4 1
msg 113 HIL_GPS 124 36 39
  time_usec <u8 1
  lat <i4 1
  lon <i4 1
  alt <i4 1
  eph <u2 1
  epv <u2 1
  vel <u2 1
  vn <i2 1
  ve <i2 1
  vd <i2 1
  cog <u2 1
  fix_type u1 1
  satellites_visible u1 1
  id u1 1
  yaw <u2 1
msg 114 HIL_OPTICAL_FLOW 237 44 44
  time_usec <u8 1
  integration_time_us <u4 1
  integrated_x <f4 1
  integrated_y <f4 1
  integrated_xgyro <f4 1
  integrated_ygyro <f4 1
  integrated_zgyro <f4 1
  time_delta_distance_us <u4 1
  distance <f4 1
  temperature <i2 1
  sensor_id u1 1
  quality u1 1
msg 115 HIL_STATE_QUATERNION 4 64 64
  time_usec <u8 1
  attitude_quaternion <f4 4
  rollspeed <f4 1
  pitchspeed <f4 1
  yawspeed <f4 1
  lat <i4 1
  lon <i4 1
  alt <i4 1
  vx <i2 1
  vy <i2 1
  vz <i2 1
  ind_airspeed <u2 1
  true_airspeed <u2 1
  xacc <i2 1
  yacc <i2 1
  zacc <i2 1
msg 116 SCALED_IMU2 76 22 24
  time_boot_ms <u4 1
  xacc <i2 1
  yacc <i2 1
  zacc <i2 1
  xgyro <i2 1
  ygyro <i2 1
  zgyro <i2 1
  xmag <i2 1
  ymag <i2 1
  zmag <i2 1
  temperature <i2 1
msg 117 LOG_REQUEST_LIST 128 6 6
  start <u2 1
  end <u2 1
  target_system u1 1
  target_component u1 1
msg 118 LOG_ENTRY 56 14 14
  time_utc <u4 1
  size <u4 1
  id <u2 1
  num_logs <u2 1
  last_log_num <u2 1
msg 119 LOG_REQUEST_DATA 116 12 12
  ofs <u4 1
  count <u4 1
  id <u2 1
  target_system u1 1
  target_component u1 1
msg 120 LOG_DATA 134 97 97
  ofs <u4 1
  id <u2 1
  count u1 1
  data u1 90
msg 121 LOG_ERASE 237 2 2
  target_system u1 1
  target_component u1 1
msg 122 LOG_REQUEST_END 203 2 2
  target_system u1 1
  target_component u1 1
msg 123 GPS_INJECT_DATA 250 113 113
  target_system u1 1
  target_component u1 1
  len u1 1
  data u1 110
msg 124 GPS2_RAW 87 35 57
  time_usec <u8 1
  lat <i4 1
  lon <i4 1
  alt <i4 1
  dgps_age <u4 1
  eph <u2 1
  epv <u2 1
  vel <u2 1
  cog <u2 1
  fix_type u1 1
  satellites_visible u1 1
  dgps_numch u1 1
  yaw <u2 1
  alt_ellipsoid <i4 1
  h_acc <u4 1
  v_acc <u4 1
  vel_acc <u4 1
  hdg_acc <u4 1
msg 125 POWER_STATUS 203 6 6
  Vcc <u2 1
  Vservo <u2 1
  flags <u2 1
msg 126 SERIAL_CONTROL 220 79 79
  baudrate <u4 1
  timeout <u2 1
  device u1 1
  flags u1 1
  count u1 1
  data u1 70
msg 127 GPS_RTK 25 35 35
  time_last_baseline_ms <u4 1
  tow <u4 1
  baseline_a_mm <i4 1
  baseline_b_mm <i4 1
  baseline_c_mm <i4 1
  accuracy <u4 1
  iar_num_hypotheses <i4 1
  wn <u2 1
  rtk_receiver_id u1 1
  rtk_health u1 1
  rtk_rate u1 1
  nsats u1 1
  baseline_coords_type u1 1
msg 128 GPS2_RTK 226 35 35
  time_last_baseline_ms <u4 1
  tow <u4 1
  baseline_a_mm <i4 1
  baseline_b_mm <i4 1
  baseline_c_mm <i4 1
  accuracy <u4 1
  iar_num_hypotheses <i4 1
  wn <u2 1
  rtk_receiver_id u1 1
  rtk_health u1 1
  rtk_rate u1 1
  nsats u1 1
  baseline_coords_type u1 1
msg 129 SCALED_IMU3 46 22 24
  time_boot_ms <u4 1
  xacc <i2 1
  yacc <i2 1
  zacc <i2 1
  xgyro <i2 1
  ygyro <i2 1
  zgyro <i2 1
  xmag <i2 1
  ymag <i2 1
  zmag <i2 1
  temperature <i2 1
msg 130 DATA_TRANSMISSION_HANDSHAKE 29 13 13
  size <u4 1
  width <u2 1
  height <u2 1
  packets <u2 1
  type u1 1
  payload u1 1
  jpg_quality u1 1
msg 131 ENCAPSULATED_DATA 223 255 255
  seqnr <u2 1
  data u1 253
msg 132 DISTANCE_SENSOR 85 14 39
  time_boot_ms <u4 1
  min_distance <u2 1
  max_distance <u2 1
  current_distance <u2 1
  type u1 1
  id u1 1
  orientation u1 1
  covariance u1 1
  horizontal_fov <f4 1
  vertical_fov <f4 1
  quaternion <f4 4
  signal_quality u1 1
msg 133 TERRAIN_REQUEST 6 18 18
  mask <u8 1
  lat <i4 1
  lon <i4 1
  grid_spacing <u2 1
msg 134 TERRAIN_DATA 229 43 43
  lat <i4 1
  lon <i4 1
  grid_spacing <u2 1
  data <i2 16
  gridbit u1 1
msg 135 TERRAIN_CHECK 203 8 8
  lat <i4 1
  lon <i4 1
msg 136 TERRAIN_REPORT 1 22 22
  lat <i4 1
  lon <i4 1
  terrain_height <f4 1
  current_height <f4 1
  spacing <u2 1
  pending <u2 1
  loaded <u2 1
msg 137 SCALED_PRESSURE2 195 14 16
  time_boot_ms <u4 1
  press_abs <f4 1
  press_diff <f4 1
  temperature <i2 1
  temperature_press_diff <i2 1
msg 138 ATT_POS_MOCAP 109 36 120
  time_usec <u8 1
  q <f4 4
  x <f4 1
  y <f4 1
  z <f4 1
  covariance <f4 21
msg 139 SET_ACTUATOR_CONTROL_TARGET 168 43 43
  time_usec <u8 1
  controls <f4 8
  group_mlx u1 1
  target_system u1 1
  target_component u1 1
msg 140 ACTUATOR_CONTROL_TARGET 181 41 41
  time_usec <u8 1
  controls <f4 8
  group_mlx u1 1
msg 141 ALTITUDE 47 32 32
  time_usec <u8 1
  altitude_monotonic <f4 1
  altitude_amsl <f4 1
  altitude_local <f4 1
  altitude_relative <f4 1
  altitude_terrain <f4 1
  bottom_clearance <f4 1
msg 142 RESOURCE_REQUEST 72 243 243
  request_id u1 1
  uri_type u1 1
  uri u1 120
  transfer_type u1 1
  storage u1 120
msg 143 SCALED_PRESSURE3 131 14 16
  time_boot_ms <u4 1
  press_abs <f4 1
  press_diff <f4 1
  temperature <i2 1
  temperature_press_diff <i2 1
msg 144 FOLLOW_TARGET 127 93 93
  timestamp <u8 1
  custom_state <u8 1
  lat <i4 1
  lon <i4 1
  alt <f4 1
  vel <f4 3
  acc <f4 3
  attitude_q <f4 4
  rates <f4 3
  position_cov <f4 3
  est_capabilities u1 1
msg 146 CONTROL_SYSTEM_STATE 103 100 100
  time_usec <u8 1
  x_acc <f4 1
  y_acc <f4 1
  z_acc <f4 1
  x_vel <f4 1
  y_vel <f4 1
  z_vel <f4 1
  x_pos <f4 1
  y_pos <f4 1
  z_pos <f4 1
  airspeed <f4 1
  vel_variance <f4 3
  pos_variance <f4 3
  q <f4 4
  roll_rate <f4 1
  pitch_rate <f4 1
  yaw_rate <f4 1
msg 147 BATTERY_STATUS 154 36 54
  current_consumed <i4 1
  energy_consumed <i4 1
  temperature <i2 1
  voltages <u2 10
  current_battery <i2 1
  id u1 1
  battery_function u1 1
  type u1 1
  battery_remaining i1 1
  time_remaining <i4 1
  charge_state u1 1
  voltages_ext <u2 4
  mode u1 1
  fault_bitmask <u4 1
msg 148 AUTOPILOT_VERSION 178 60 78
  capabilities <u8 1
  uid <u8 1
  flight_sw_version <u4 1
  middleware_sw_version <u4 1
  os_sw_version <u4 1
  board_version <u4 1
  vendor_id <u2 1
  product_id <u2 1
  flight_custom_version u1 8
  middleware_custom_version u1 8
  os_custom_version u1 8
  uid2 u1 18
msg 149 LANDING_TARGET 200 30 60
  time_usec <u8 1
  angle_x <f4 1
  angle_y <f4 1
  distance <f4 1
  size_x <f4 1
  size_y <f4 1
  target_num u1 1
  frame u1 1
  x <f4 1
  y <f4 1
  z <f4 1
  q <f4 4
  type u1 1
  position_valid u1 1
msg 150 SENSOR_OFFSETS 134 42 42
  mag_declination <f4 1
  raw_press <i4 1
  raw_temp <i4 1
  gyro_cal_x <f4 1
  gyro_cal_y <f4 1
  gyro_cal_z <f4 1
  accel_cal_x <f4 1
  accel_cal_y <f4 1
  accel_cal_z <f4 1
  mag_ofs_x <i2 1
  mag_ofs_y <i2 1
  mag_ofs_z <i2 1
msg 151 SET_MAG_OFFSETS 219 8 8
  mag_ofs_x <i2 1
  mag_ofs_y <i2 1
  mag_ofs_z <i2 1
  target_system u1 1
  target_component u1 1
msg 152 MEMINFO 208 4 8
  brkval <u2 1
  freemem <u2 1
  freemem32 <u4 1
msg 153 AP_ADC 188 12 12
  adc1 <u2 1
  adc2 <u2 1
  adc3 <u2 1
  adc4 <u2 1
  adc5 <u2 1
  adc6 <u2 1
msg 154 DIGICAM_CONFIGURE 84 15 15
  extra_value <f4 1
  shutter_speed <u2 1
  target_system u1 1
  target_component u1 1
  mode u1 1
  aperture u1 1
  iso u1 1
  exposure_type u1 1
  command_id u1 1
  engine_cut_off u1 1
  extra_param u1 1
msg 155 DIGICAM_CONTROL 22 13 13
  extra_value <f4 1
  target_system u1 1
  target_component u1 1
  session u1 1
  zoom_pos u1 1
  zoom_step i1 1
  focus_lock u1 1
  shot u1 1
  command_id u1 1
  extra_param u1 1
msg 156 MOUNT_CONFIGURE 19 6 6
  target_system u1 1
  target_component u1 1
  mount_mode u1 1
  stab_roll u1 1
  stab_pitch u1 1
  stab_yaw u1 1
msg 157 MOUNT_CONTROL 21 15 15
  input_a <i4 1
  input_b <i4 1
  input_c <i4 1
  target_system u1 1
  target_component u1 1
  save_position u1 1
msg 158 MOUNT_STATUS 134 14 15
  pointing_a <i4 1
  pointing_b <i4 1
  pointing_c <i4 1
  target_system u1 1
  target_component u1 1
  mount_mode u1 1
msg 160 FENCE_POINT 78 12 12
  lat <f4 1
  lng <f4 1
  target_system u1 1
  target_component u1 1
  idx u1 1
  count u1 1
msg 161 FENCE_FETCH_POINT 68 3 3
  target_system u1 1
  target_component u1 1
  idx u1 1
msg 162 FENCE_STATUS 189 8 9
  breach_time <u4 1
  breach_count <u2 1
  breach_status u1 1
  breach_type u1 1
  breach_mitigation u1 1
msg 163 AHRS 127 28 28
  omegaIx <f4 1
  omegaIy <f4 1
  omegaIz <f4 1
  accel_weight <f4 1
  renorm_val <f4 1
  error_rp <f4 1
  error_yaw <f4 1
msg 164 SIMSTATE 154 44 44
  roll <f4 1
  pitch <f4 1
  yaw <f4 1
  xacc <f4 1
  yacc <f4 1
  zacc <f4 1
  xgyro <f4 1
  ygyro <f4 1
  zgyro <f4 1
  lat <i4 1
  lng <i4 1
msg 165 HWSTATUS 21 3 3
  Vcc <u2 1
  I2Cerr u1 1
msg 166 RADIO 21 9 9
  rxerrors <u2 1
  fixed <u2 1
  rssi u1 1
  remrssi u1 1
  txbuf u1 1
  noise u1 1
  remnoise u1 1
msg 167 LIMITS_STATUS 144 22 22
  last_trigger <u4 1
  last_action <u4 1
  last_recovery <u4 1
  last_clear <u4 1
  breach_count <u2 1
  limits_state u1 1
  mods_enabled u1 1
  mods_required u1 1
  mods_triggered u1 1
msg 168 WIND 1 12 12
  direction <f4 1
  speed <f4 1
  speed_z <f4 1
msg 169 DATA16 234 18 18
  type u1 1
  len u1 1
  data u1 16
msg 170 DATA32 73 34 34
  type u1 1
  len u1 1
  data u1 32
msg 171 DATA64 181 66 66
  type u1 1
  len u1 1
  data u1 64
msg 172 DATA96 22 98 98
  type u1 1
  len u1 1
  data u1 96
msg 173 RANGEFINDER 83 8 8
  distance <f4 1
  voltage <f4 1
msg 174 AIRSPEED_AUTOCAL 167 48 48
  vx <f4 1
  vy <f4 1
  vz <f4 1
  diff_pressure <f4 1
  EAS2TAS <f4 1
  ratio <f4 1
  state_x <f4 1
  state_y <f4 1
  state_z <f4 1
  Pax <f4 1
  Pby <f4 1
  Pcz <f4 1
msg 175 RALLY_POINT 138 19 19
  lat <i4 1
  lng <i4 1
  alt <i2 1
  break_alt <i2 1
  land_dir <u2 1
  target_system u1 1
  target_component u1 1
  idx u1 1
  count u1 1
  flags u1 1
msg 176 RALLY_FETCH_POINT 234 3 3
  target_system u1 1
  target_component u1 1
  idx u1 1
msg 177 COMPASSMOT_STATUS 240 20 20
  current <f4 1
  CompensationX <f4 1
  CompensationY <f4 1
  CompensationZ <f4 1
  throttle <u2 1
  interference <u2 1
msg 178 AHRS2 47 24 24
  roll <f4 1
  pitch <f4 1
  yaw <f4 1
  altitude <f4 1
  lat <i4 1
  lng <i4 1
msg 179 CAMERA_STATUS 189 29 29
  time_usec <u8 1
  p1 <f4 1
  p2 <f4 1
  p3 <f4 1
  p4 <f4 1
  img_idx <u2 1
  target_system u1 1
  cam_idx u1 1
  event_id u1 1
msg 180 CAMERA_FEEDBACK 52 45 47
  time_usec <u8 1
  lat <i4 1
  lng <i4 1
  alt_msl <f4 1
  alt_rel <f4 1
  roll <f4 1
  pitch <f4 1
  yaw <f4 1
  foc_len <f4 1
  img_idx <u2 1
  target_system u1 1
  cam_idx u1 1
  flags u1 1
  completed_captures <u2 1
msg 181 BATTERY2 174 4 4
  voltage <u2 1
  current_battery <i2 1
msg 182 AHRS3 229 40 40
  roll <f4 1
  pitch <f4 1
  yaw <f4 1
  altitude <f4 1
  lat <i4 1
  lng <i4 1
  v1 <f4 1
  v2 <f4 1
  v3 <f4 1
  v4 <f4 1
msg 183 AUTOPILOT_VERSION_REQUEST 85 2 2
  target_system u1 1
  target_component u1 1
msg 184 REMOTE_LOG_DATA_BLOCK 159 206 206
  seqno <u4 1
  target_system u1 1
  target_component u1 1
  data u1 200
msg 185 REMOTE_LOG_BLOCK_STATUS 186 7 7
  seqno <u4 1
  target_system u1 1
  target_component u1 1
  status u1 1
msg 186 LED_CONTROL 72 29 29
  target_system u1 1
  target_component u1 1
  instance u1 1
  pattern u1 1
  custom_len u1 1
  custom_bytes u1 24
msg 191 MAG_CAL_PROGRESS 92 27 27
  direction_x <f4 1
  direction_y <f4 1
  direction_z <f4 1
  compass_id u1 1
  cal_mask u1 1
  cal_status u1 1
  attempt u1 1
  completion_pct u1 1
  completion_mask u1 10
msg 192 MAG_CAL_REPORT 36 44 54
  fitness <f4 1
  ofs_x <f4 1
  ofs_y <f4 1
  ofs_z <f4 1
  diag_x <f4 1
  diag_y <f4 1
  diag_z <f4 1
  offdiag_x <f4 1
  offdiag_y <f4 1
  offdiag_z <f4 1
  compass_id u1 1
  cal_mask u1 1
  cal_status u1 1
  autosaved u1 1
  orientation_confidence <f4 1
  old_orientation u1 1
  new_orientation u1 1
  scale_factor <f4 1
msg 193 EKF_STATUS_REPORT 71 22 26
  velocity_variance <f4 1
  pos_horiz_variance <f4 1
  pos_vert_variance <f4 1
  compass_variance <f4 1
  terrain_alt_variance <f4 1
  flags <u2 1
  airspeed_variance <f4 1
msg 194 PID_TUNING 98 25 33
  desired <f4 1
  achieved <f4 1
  FF <f4 1
  P <f4 1
  I <f4 1
  D <f4 1
  axis u1 1
  SRate <f4 1
  PDmod <f4 1
msg 195 DEEPSTALL 120 37 37
  landing_lat <i4 1
  landing_lon <i4 1
  path_lat <i4 1
  path_lon <i4 1
  arc_entry_lat <i4 1
  arc_entry_lon <i4 1
  altitude <f4 1
  expected_travel_distance <f4 1
  cross_track_error <f4 1
  stage u1 1
msg 200 GIMBAL_REPORT 134 42 42
  delta_time <f4 1
  delta_angle_x <f4 1
  delta_angle_y <f4 1
  delta_angle_z <f4 1
  delta_velocity_x <f4 1
  delta_velocity_y <f4 1
  delta_velocity_z <f4 1
  joint_roll <f4 1
  joint_el <f4 1
  joint_az <f4 1
  target_system u1 1
  target_component u1 1
msg 201 GIMBAL_CONTROL 205 14 14
  demanded_rate_x <f4 1
  demanded_rate_y <f4 1
  demanded_rate_z <f4 1
  target_system u1 1
  target_component u1 1
msg 214 GIMBAL_TORQUE_CMD_REPORT 69 8 8
  rl_torque_cmd <i2 1
  el_torque_cmd <i2 1
  az_torque_cmd <i2 1
  target_system u1 1
  target_component u1 1
msg 215 GOPRO_HEARTBEAT 101 3 3
  status u1 1
  capture_mode u1 1
  flags u1 1
msg 216 GOPRO_GET_REQUEST 50 3 3
  target_system u1 1
  target_component u1 1
  cmd_id u1 1
msg 217 GOPRO_GET_RESPONSE 202 6 6
  cmd_id u1 1
  status u1 1
  value u1 4
msg 218 GOPRO_SET_REQUEST 17 7 7
  target_system u1 1
  target_component u1 1
  cmd_id u1 1
  value u1 4
msg 219 GOPRO_SET_RESPONSE 162 2 2
  cmd_id u1 1
  status u1 1
msg 225 EFI_STATUS 208 65 73
  ecu_index <f4 1
  rpm <f4 1
  fuel_consumed <f4 1
  fuel_flow <f4 1
  engine_load <f4 1
  throttle_position <f4 1
  spark_dwell_time <f4 1
  barometric_pressure <f4 1
  intake_manifold_pressure <f4 1
  intake_manifold_temperature <f4 1
  cylinder_head_temperature <f4 1
  ignition_timing <f4 1
  injection_time <f4 1
  exhaust_gas_temperature <f4 1
  throttle_out <f4 1
  pt_compensation <f4 1
  health u1 1
  ignition_voltage <f4 1
  fuel_pressure <f4 1
msg 226 RPM 207 8 8
  rpm1 <f4 1
  rpm2 <f4 1
msg 230 ESTIMATOR_STATUS 163 42 42
  time_usec <u8 1
  vel_ratio <f4 1
  pos_horiz_ratio <f4 1
  pos_vert_ratio <f4 1
  mag_ratio <f4 1
  hagl_ratio <f4 1
  tas_ratio <f4 1
  pos_horiz_accuracy <f4 1
  pos_vert_accuracy <f4 1
  flags <u2 1
msg 231 WIND_COV 105 40 40
  time_usec <u8 1
  wind_x <f4 1
  wind_y <f4 1
  wind_z <f4 1
  var_horiz <f4 1
  var_vert <f4 1
  wind_alt <f4 1
  horiz_accuracy <f4 1
  vert_accuracy <f4 1
msg 232 GPS_INPUT 151 63 65
  time_usec <u8 1
  time_week_ms <u4 1
  lat <i4 1
  lon <i4 1
  alt <f4 1
  hdop <f4 1
  vdop <f4 1
  vn <f4 1
  ve <f4 1
  vd <f4 1
  speed_accuracy <f4 1
  horiz_accuracy <f4 1
  vert_accuracy <f4 1
  ignore_flags <u2 1
  time_week <u2 1
  gps_id u1 1
  fix_type u1 1
  satellites_visible u1 1
  yaw <u2 1
msg 233 GPS_RTCM_DATA 35 182 182
  flags u1 1
  len u1 1
  data u1 180
msg 234 HIGH_LATENCY 150 40 40
  custom_mode <u4 1
  latitude <i4 1
  longitude <i4 1
  roll <i2 1
  pitch <i2 1
  heading <u2 1
  heading_sp <i2 1
  altitude_amsl <i2 1
  altitude_sp <i2 1
  wp_distance <u2 1
  base_mode u1 1
  landed_state u1 1
  throttle i1 1
  airspeed u1 1
  airspeed_sp u1 1
  groundspeed u1 1
  climb_rate i1 1
  gps_nsat u1 1
  gps_fix_type u1 1
  battery_remaining u1 1
  temperature i1 1
  temperature_air i1 1
  failsafe u1 1
  wp_num u1 1
msg 235 HIGH_LATENCY2 179 42 42
  timestamp <u4 1
  latitude <i4 1
  longitude <i4 1
  custom_mode <u2 1
  altitude <i2 1
  target_altitude <i2 1
  target_distance <u2 1
  wp_num <u2 1
  failure_flags <u2 1
  type u1 1
  autopilot u1 1
  heading u1 1
  target_heading u1 1
  throttle u1 1
  airspeed u1 1
  airspeed_sp u1 1
  groundspeed u1 1
  windspeed u1 1
  wind_heading u1 1
  eph u1 1
  epv u1 1
  temperature_air i1 1
  climb_rate i1 1
  battery i1 1
  custom0 i1 1
  custom1 i1 1
  custom2 i1 1
msg 241 VIBRATION 90 32 32
  time_usec <u8 1
  vibration_x <f4 1
  vibration_y <f4 1
  vibration_z <f4 1
  clipping_0 <u4 1
  clipping_1 <u4 1
  clipping_2 <u4 1
msg 242 HOME_POSITION 104 52 60
  latitude <i4 1
  longitude <i4 1
  altitude <i4 1
  x <f4 1
  y <f4 1
  z <f4 1
  q <f4 4
  approach_x <f4 1
  approach_y <f4 1
  approach_z <f4 1
  time_usec <u8 1
msg 243 SET_HOME_POSITION 85 53 61
  latitude <i4 1
  longitude <i4 1
  altitude <i4 1
  x <f4 1
  y <f4 1
  z <f4 1
  q <f4 4
  approach_x <f4 1
  approach_y <f4 1
  approach_z <f4 1
  target_system u1 1
  time_usec <u8 1
msg 244 MESSAGE_INTERVAL 95 6 6
  interval_us <i4 1
  message_id <u2 1
msg 245 EXTENDED_SYS_STATE 130 2 2
  vtol_state u1 1
  landed_state u1 1
msg 246 ADSB_VEHICLE 184 38 38
  ICAO_address <u4 1
  lat <i4 1
  lon <i4 1
  altitude <i4 1
  heading <u2 1
  hor_velocity <u2 1
  ver_velocity <i2 1
  flags <u2 1
  squawk <u2 1
  altitude_type u1 1
  callsign S9 1
  emitter_type u1 1
  tslc u1 1
msg 247 COLLISION 81 19 19
  id <u4 1
  time_to_minimum_delta <f4 1
  altitude_minimum_delta <f4 1
  horizontal_minimum_delta <f4 1
  src u1 1
  action u1 1
  threat_level u1 1
msg 248 V2_EXTENSION 8 254 254
  message_type <u2 1
  target_network u1 1
  target_system u1 1
  target_component u1 1
  payload u1 249
msg 249 MEMORY_VECT 204 36 36
  address <u2 1
  ver u1 1
  type u1 1
  value i1 32
msg 250 DEBUG_VECT 49 30 30
  time_usec <u8 1
  x <f4 1
  y <f4 1
  z <f4 1
  name S10 1
msg 251 NAMED_VALUE_FLOAT 170 18 18
  time_boot_ms <u4 1
  value <f4 1
  name S10 1
msg 252 NAMED_VALUE_INT 44 18 18
  time_boot_ms <u4 1
  value <i4 1
  name S10 1
msg 253 STATUSTEXT 83 51 54
  severity u1 1
  text S50 1
  id <u2 1
  chunk_seq u1 1
msg 254 DEBUG 46 9 9
  time_boot_ms <u4 1
  value <f4 1
  ind u1 1
msg 256 SETUP_SIGNING 71 42 42
  initial_timestamp <u8 1
  target_system u1 1
  target_component u1 1
  secret_key u1 32
msg 257 BUTTON_CHANGE 131 9 9
  time_boot_ms <u4 1
  last_change_ms <u4 1
  state u1 1
msg 258 PLAY_TUNE 187 32 232
  target_system u1 1
  target_component u1 1
  tune S30 1
  tune2 S200 1
msg 259 CAMERA_INFORMATION 92 235 237
  time_boot_ms <u4 1
  firmware_version <u4 1
  focal_length <f4 1
  sensor_size_h <f4 1
  sensor_size_v <f4 1
  flags <u4 1
  resolution_h <u2 1
  resolution_v <u2 1
  cam_definition_version <u2 1
  vendor_name u1 32
  model_name u1 32
  lens_id u1 1
  cam_definition_uri S140 1
  gimbal_device_id u1 1
  camera_device_id u1 1
msg 260 CAMERA_SETTINGS 146 5 14
  time_boot_ms <u4 1
  mode_id u1 1
  zoomLevel <f4 1
  focusLevel <f4 1
  camera_device_id u1 1
msg 261 STORAGE_INFORMATION 179 27 61
  time_boot_ms <u4 1
  total_capacity <f4 1
  used_capacity <f4 1
  available_capacity <f4 1
  read_speed <f4 1
  write_speed <f4 1
  storage_id u1 1
  storage_count u1 1
  status u1 1
  type u1 1
  name S32 1
  storage_usage u1 1
msg 262 CAMERA_CAPTURE_STATUS 12 18 23
  time_boot_ms <u4 1
  image_interval <f4 1
  recording_time_ms <u4 1
  available_capacity <f4 1
  image_status u1 1
  video_status u1 1
  image_count <i4 1
  camera_device_id u1 1
msg 263 CAMERA_IMAGE_CAPTURED 133 255 255
  time_utc <u8 1
  time_boot_ms <u4 1
  lat <i4 1
  lon <i4 1
  alt <i4 1
  relative_alt <i4 1
  q <f4 4
  image_index <i4 1
  camera_id u1 1
  capture_result i1 1
  file_url S205 1
msg 264 FLIGHT_INFORMATION 49 28 32
  arming_time_utc <u8 1
  takeoff_time_utc <u8 1
  flight_uuid <u8 1
  time_boot_ms <u4 1
  landing_time <u4 1
msg 265 MOUNT_ORIENTATION 26 16 20
  time_boot_ms <u4 1
  roll <f4 1
  pitch <f4 1
  yaw <f4 1
  yaw_absolute <f4 1
msg 266 LOGGING_DATA 193 255 255
  sequence <u2 1
  target_system u1 1
  target_component u1 1
  length u1 1
  first_message_offset u1 1
  data u1 249
msg 267 LOGGING_DATA_ACKED 35 255 255
  sequence <u2 1
  target_system u1 1
  target_component u1 1
  length u1 1
  first_message_offset u1 1
  data u1 249
msg 268 LOGGING_ACK 14 4 4
  sequence <u2 1
  target_system u1 1
  target_component u1 1
msg 269 VIDEO_STREAM_INFORMATION 109 213 215
  framerate <f4 1
  bitrate <u4 1
  flags <u2 1
  resolution_h <u2 1
  resolution_v <u2 1
  rotation <u2 1
  hfov <u2 1
  stream_id u1 1
  count u1 1
  type u1 1
  name S32 1
  uri S160 1
  encoding u1 1
  camera_device_id u1 1
msg 270 VIDEO_STREAM_STATUS 59 19 20
  framerate <f4 1
  bitrate <u4 1
  flags <u2 1
  resolution_h <u2 1
  resolution_v <u2 1
  rotation <u2 1
  hfov <u2 1
  stream_id u1 1
  camera_device_id u1 1
msg 271 CAMERA_FOV_STATUS 22 52 53
  time_boot_ms <u4 1
  lat_camera <i4 1
  lon_camera <i4 1
  alt_camera <i4 1
  lat_image <i4 1
  lon_image <i4 1
  alt_image <i4 1
  q <f4 4
  hfov <f4 1
  vfov <f4 1
  camera_device_id u1 1
msg 275 CAMERA_TRACKING_IMAGE_STATUS 126 31 32
  point_x <f4 1
  point_y <f4 1
  radius <f4 1
  rec_top_x <f4 1
  rec_top_y <f4 1
  rec_bottom_x <f4 1
  rec_bottom_y <f4 1
  tracking_status u1 1
  tracking_mode u1 1
  target_data u1 1
  camera_device_id u1 1
msg 276 CAMERA_TRACKING_GEO_STATUS 18 49 50
  lat <i4 1
  lon <i4 1
  alt <f4 1
  h_acc <f4 1
  v_acc <f4 1
  vel_n <f4 1
  vel_e <f4 1
  vel_d <f4 1
  vel_acc <f4 1
  dist <f4 1
  hdg <f4 1
  hdg_acc <f4 1
  tracking_status u1 1
  camera_device_id u1 1
msg 277 CAMERA_THERMAL_RANGE 62 30 30
  time_boot_ms <u4 1
  max <f4 1
  max_point_x <f4 1
  max_point_y <f4 1
  min <f4 1
  min_point_x <f4 1
  min_point_y <f4 1
  stream_id u1 1
  camera_device_id u1 1
msg 280 GIMBAL_MANAGER_INFORMATION 70 33 33
  time_boot_ms <u4 1
  cap_flags <u4 1
  roll_min <f4 1
  roll_max <f4 1
  pitch_min <f4 1
  pitch_max <f4 1
  yaw_min <f4 1
  yaw_max <f4 1
  gimbal_device_id u1 1
msg 281 GIMBAL_MANAGER_STATUS 48 13 13
  time_boot_ms <u4 1
  flags <u4 1
  gimbal_device_id u1 1
  primary_control_sysid u1 1
  primary_control_compid u1 1
  secondary_control_sysid u1 1
  secondary_control_compid u1 1
msg 282 GIMBAL_MANAGER_SET_ATTITUDE 123 35 35
  flags <u4 1
  q <f4 4
  angular_velocity_x <f4 1
  angular_velocity_y <f4 1
  angular_velocity_z <f4 1
  target_system u1 1
  target_component u1 1
  gimbal_device_id u1 1
msg 283 GIMBAL_DEVICE_INFORMATION 74 144 149
  uid <u8 1
  time_boot_ms <u4 1
  firmware_version <u4 1
  hardware_version <u4 1
  roll_min <f4 1
  roll_max <f4 1
  pitch_min <f4 1
  pitch_max <f4 1
  yaw_min <f4 1
  yaw_max <f4 1
  cap_flags <u2 1
  custom_cap_flags <u2 1
  vendor_name S32 1
  model_name S32 1
  custom_name S32 1
  gimbal_device_id u1 1
  cap_flags2 <u4 1
msg 284 GIMBAL_DEVICE_SET_ATTITUDE 99 32 32
  q <f4 4
  angular_velocity_x <f4 1
  angular_velocity_y <f4 1
  angular_velocity_z <f4 1
  flags <u2 1
  target_system u1 1
  target_component u1 1
msg 285 GIMBAL_DEVICE_ATTITUDE_STATUS 137 40 49
  time_boot_ms <u4 1
  q <f4 4
  angular_velocity_x <f4 1
  angular_velocity_y <f4 1
  angular_velocity_z <f4 1
  failure_flags <u4 1
  flags <u2 1
  target_system u1 1
  target_component u1 1
  delta_yaw <f4 1
  delta_yaw_velocity <f4 1
  gimbal_device_id u1 1
msg 286 AUTOPILOT_STATE_FOR_GIMBAL_DEVICE 210 53 57
  time_boot_us <u8 1
  q <f4 4
  q_estimated_delay_us <u4 1
  vx <f4 1
  vy <f4 1
  vz <f4 1
  v_estimated_delay_us <u4 1
  feed_forward_angular_velocity_z <f4 1
  estimator_status <u2 1
  target_system u1 1
  target_component u1 1
  landed_state u1 1
  angular_velocity_z <f4 1
msg 287 GIMBAL_MANAGER_SET_PITCHYAW 1 23 23
  flags <u4 1
  pitch <f4 1
  yaw <f4 1
  pitch_rate <f4 1
  yaw_rate <f4 1
  target_system u1 1
  target_component u1 1
  gimbal_device_id u1 1
msg 288 GIMBAL_MANAGER_SET_MANUAL_CONTROL 20 23 23
  flags <u4 1
  pitch <f4 1
  yaw <f4 1
  pitch_rate <f4 1
  yaw_rate <f4 1
  target_system u1 1
  target_component u1 1
  gimbal_device_id u1 1
msg 295 AIRSPEED 234 12 12
  airspeed <f4 1
  raw_press <f4 1
  temperature <i2 1
  id u1 1
  flags u1 1
msg 296 GLOBAL_POSITION_SENSOR 158 41 41
  time_usec <u8 1
  processing_time <u4 1
  lat <i4 1
  lon <i4 1
  alt_ellipsoid <f4 1
  alt <f4 1
  eph <f4 1
  epv <f4 1
  target_system u1 1
  target_component u1 1
  id u1 1
  source u1 1
  flags u1 1
msg 299 WIFI_CONFIG_AP 19 96 96
  ssid S32 1
  password S64 1
msg 301 AIS_VESSEL 243 58 58
  MMSI <u4 1
  lat <i4 1
  lon <i4 1
  COG <u2 1
  heading <u2 1
  velocity <u2 1
  dimension_bow <u2 1
  dimension_stern <u2 1
  tslc <u2 1
  flags <u2 1
  turn_rate i1 1
  navigational_status u1 1
  type u1 1
  dimension_port u1 1
  dimension_starboard u1 1
  callsign S7 1
  name S20 1
msg 310 UAVCAN_NODE_STATUS 28 17 17
  time_usec <u8 1
  uptime_sec <u4 1
  vendor_specific_status_code <u2 1
  health u1 1
  mode u1 1
  sub_mode u1 1
msg 311 UAVCAN_NODE_INFO 95 116 116
  time_usec <u8 1
  uptime_sec <u4 1
  sw_vcs_commit <u4 1
  name S80 1
  hw_version_major u1 1
  hw_version_minor u1 1
  hw_unique_id u1 16
  sw_version_major u1 1
  sw_version_minor u1 1
msg 320 PARAM_EXT_REQUEST_READ 243 20 20
  param_index <i2 1
  target_system u1 1
  target_component u1 1
  param_id S16 1
msg 321 PARAM_EXT_REQUEST_LIST 88 2 2
  target_system u1 1
  target_component u1 1
msg 322 PARAM_EXT_VALUE 243 149 149
  param_count <u2 1
  param_index <u2 1
  param_id S16 1
  param_value S128 1
  param_type u1 1
msg 323 PARAM_EXT_SET 78 147 147
  target_system u1 1
  target_component u1 1
  param_id S16 1
  param_value S128 1
  param_type u1 1
msg 324 PARAM_EXT_ACK 132 146 146
  param_id S16 1
  param_value S128 1
  param_type u1 1
  param_result u1 1
msg 330 OBSTACLE_DISTANCE 23 158 167
  time_usec <u8 1
  distances <u2 72
  min_distance <u2 1
  max_distance <u2 1
  sensor_type u1 1
  increment u1 1
  increment_f <f4 1
  angle_offset <f4 1
  frame u1 1
msg 331 ODOMETRY 91 230 233
  time_usec <u8 1
  x <f4 1
  y <f4 1
  z <f4 1
  q <f4 4
  vx <f4 1
  vy <f4 1
  vz <f4 1
  rollspeed <f4 1
  pitchspeed <f4 1
  yawspeed <f4 1
  pose_covariance <f4 21
  velocity_covariance <f4 21
  frame_id u1 1
  child_frame_id u1 1
  reset_counter u1 1
  estimator_type u1 1
  quality i1 1
msg 332 TRAJECTORY_REPRESENTATION_WAYPOINTS 236 239 239
  time_usec <u8 1
  pos_x <f4 5
  pos_y <f4 5
  pos_z <f4 5
  vel_x <f4 5
  vel_y <f4 5
  vel_z <f4 5
  acc_x <f4 5
  acc_y <f4 5
  acc_z <f4 5
  pos_yaw <f4 5
  vel_yaw <f4 5
  command <u2 5
  valid_points u1 1
msg 333 TRAJECTORY_REPRESENTATION_BEZIER 231 109 109
  time_usec <u8 1
  pos_x <f4 5
  pos_y <f4 5
  pos_z <f4 5
  delta <f4 5
  pos_yaw <f4 5
  valid_points u1 1
msg 335 ISBD_LINK_STATUS 225 24 24
  timestamp <u8 1
  last_heartbeat <u8 1
  failed_sessions <u2 1
  successful_sessions <u2 1
  signal_quality u1 1
  ring_pending u1 1
  tx_session_pending u1 1
  rx_session_pending u1 1
msg 339 RAW_RPM 199 5 5
  frequency <f4 1
  index u1 1
msg 340 UTM_GLOBAL_POSITION 99 70 70
  time <u8 1
  lat <i4 1
  lon <i4 1
  alt <i4 1
  relative_alt <i4 1
  next_lat <i4 1
  next_lon <i4 1
  next_alt <i4 1
  vx <i2 1
  vy <i2 1
  vz <i2 1
  h_acc <u2 1
  v_acc <u2 1
  vel_acc <u2 1
  update_rate <u2 1
  uas_id u1 18
  flight_state u1 1
  flags u1 1
msg 345 PARAM_ERROR 209 21 21
  param_index <i2 1
  target_system u1 1
  target_component u1 1
  param_id S16 1
  error u1 1
msg 350 DEBUG_FLOAT_ARRAY 232 20 252
  time_usec <u8 1
  array_id <u2 1
  name S10 1
  data <f4 58
msg 360 ORBIT_EXECUTION_STATUS 11 25 25
  time_usec <u8 1
  radius <f4 1
  x <i4 1
  y <i4 1
  z <f4 1
  frame u1 1
msg 370 SMART_BATTERY_INFO 75 87 109
  capacity_full_specification <i4 1
  capacity_full <i4 1
  cycle_count <u2 1
  weight <u2 1
  discharge_minimum_voltage <u2 1
  charging_minimum_voltage <u2 1
  resting_minimum_voltage <u2 1
  id u1 1
  battery_function u1 1
  type u1 1
  serial_number S16 1
  device_name S50 1
  charging_maximum_voltage <u2 1
  cells_in_series u1 1
  discharge_maximum_current <u4 1
  discharge_maximum_burst_current <u4 1
  manufacture_date S11 1
msg 373 GENERATOR_STATUS 117 42 42
  status <u8 1
  battery_current <f4 1
  load_current <f4 1
  power_generated <f4 1
  bus_voltage <f4 1
  bat_current_setpoint <f4 1
  runtime <u4 1
  time_until_maintenance <i4 1
  generator_speed <u2 1
  rectifier_temperature <i2 1
  generator_temperature <i2 1
msg 375 ACTUATOR_OUTPUT_STATUS 251 140 140
  time_usec <u8 1
  active <u4 1
  actuator <f4 32
msg 376 RELAY_STATUS 199 8 8
  time_boot_ms <u4 1
  on <u2 1
  present <u2 1
msg 385 TUNNEL 147 133 133
  payload_type <u2 1
  target_system u1 1
  target_component u1 1
  payload_length u1 1
  payload u1 128
msg 386 CAN_FRAME 132 16 16
  id <u4 1
  target_system u1 1
  target_component u1 1
  bus u1 1
  len u1 1
  data u1 8
msg 387 CANFD_FRAME 4 72 72
  id <u4 1
  target_system u1 1
  target_component u1 1
  bus u1 1
  len u1 1
  data u1 64
msg 388 CAN_FILTER_MODIFY 8 37 37
  ids <u2 16
  target_system u1 1
  target_component u1 1
  bus u1 1
  operation u1 1
  num_ids u1 1
msg 390 ONBOARD_COMPUTER_STATUS 156 238 240
  time_usec <u8 1
  uptime <u4 1
  ram_usage <u4 1
  ram_total <u4 1
  storage_type <u4 4
  storage_usage <u4 4
  storage_total <u4 4
  link_type <u4 6
  link_tx_rate <u4 6
  link_rx_rate <u4 6
  link_tx_max <u4 6
  link_rx_max <u4 6
  fan_speed <i2 4
  type u1 1
  cpu_cores u1 8
  cpu_combined u1 10
  gpu_cores u1 4
  gpu_combined u1 10
  temperature_board i1 1
  temperature_core i1 8
  status_flags <u2 1
msg 9000 WHEEL_DISTANCE 113 137 137
  time_usec <u8 1
  distance <f8 16
  count u1 1
msg 9005 WINCH_STATUS 117 34 34
  time_usec <u8 1
  line_length <f4 1
  speed <f4 1
  tension <f4 1
  voltage <f4 1
  current <f4 1
  status <u4 1
  temperature <i2 1
msg 10001 UAVIONIX_ADSB_OUT_CFG 209 20 20
  ICAO <u4 1
  stallSpeed <u2 1
  callsign S9 1
  emitterType u1 1
  aircraftSize u1 1
  gpsOffsetLat u1 1
  gpsOffsetLon u1 1
  rfSelect u1 1
msg 10002 UAVIONIX_ADSB_OUT_DYNAMIC 186 41 41
  utcTime <u4 1
  gpsLat <i4 1
  gpsLon <i4 1
  gpsAlt <i4 1
  baroAltMSL <i4 1
  accuracyHor <u4 1
  accuracyVert <u2 1
  accuracyVel <u2 1
  velVert <i2 1
  velNS <i2 1
  VelEW <i2 1
  state <u2 1
  squawk <u2 1
  gpsFix u1 1
  numSats u1 1
  emergencyStatus u1 1
msg 10003 UAVIONIX_ADSB_TRANSCEIVER_HEALTH_REPORT 4 1 1
  rfHealth u1 1
msg 10004 UAVIONIX_ADSB_OUT_CFG_REGISTRATION 133 9 9
  registration S9 1
msg 10005 UAVIONIX_ADSB_OUT_CFG_FLIGHTID 103 9 9
  flight_id S9 1
msg 10006 UAVIONIX_ADSB_GET 193 4 4
  ReqMessageId <u4 1
msg 10007 UAVIONIX_ADSB_OUT_CONTROL 71 17 17
  baroAltMSL <i4 1
  squawk <u2 1
  state u1 1
  emergencyStatus u1 1
  flight_id S8 1
  x_bit u1 1
msg 10008 UAVIONIX_ADSB_OUT_STATUS 240 14 14
  squawk <u2 1
  state u1 1
  NIC_NACp u1 1
  boardTemp u1 1
  fault u1 1
  flight_id S8 1
msg 10151 LOWEHEISER_GOV_EFI 195 85 85
  volt_batt <f4 1
  curr_batt <f4 1
  curr_gen <f4 1
  curr_rot <f4 1
  fuel_level <f4 1
  throttle <f4 1
  runtime <u4 1
  until_maintenance <i4 1
  rectifier_temp <f4 1
  generator_temp <f4 1
  efi_batt <f4 1
  efi_rpm <f4 1
  efi_pw <f4 1
  efi_fuel_flow <f4 1
  efi_fuel_consumed <f4 1
  efi_baro <f4 1
  efi_mat <f4 1
  efi_clt <f4 1
  efi_tps <f4 1
  efi_exhaust_gas_temperature <f4 1
  generator_status <u2 1
  efi_status <u2 1
  efi_index u1 1
msg 11000 DEVICE_OP_READ 134 51 52
  request_id <u4 1
  target_system u1 1
  target_component u1 1
  bustype u1 1
  bus u1 1
  address u1 1
  busname S40 1
  regstart u1 1
  count u1 1
  bank u1 1
msg 11001 DEVICE_OP_READ_REPLY 15 135 136
  request_id <u4 1
  result u1 1
  regstart u1 1
  count u1 1
  data u1 128
  bank u1 1
msg 11002 DEVICE_OP_WRITE 234 179 180
  request_id <u4 1
  target_system u1 1
  target_component u1 1
  bustype u1 1
  bus u1 1
  address u1 1
  busname S40 1
  regstart u1 1
  count u1 1
  data u1 128
  bank u1 1
msg 11003 DEVICE_OP_WRITE_REPLY 64 5 5
  request_id <u4 1
  result u1 1
msg 11004 SECURE_COMMAND 11 232 232
  sequence <u4 1
  operation <u4 1
  target_system u1 1
  target_component u1 1
  data_length u1 1
  sig_length u1 1
  data u1 220
msg 11005 SECURE_COMMAND_REPLY 93 230 230
  sequence <u4 1
  operation <u4 1
  result u1 1
  data_length u1 1
  data u1 220
msg 11010 ADAP_TUNING 46 49 49
  desired <f4 1
  achieved <f4 1
  error <f4 1
  theta <f4 1
  omega <f4 1
  sigma <f4 1
  theta_dot <f4 1
  omega_dot <f4 1
  sigma_dot <f4 1
  f <f4 1
  f_dot <f4 1
  u <f4 1
  axis u1 1
msg 11011 VISION_POSITION_DELTA 106 44 44
  time_usec <u8 1
  time_delta_usec <u8 1
  angle_delta <f4 3
  position_delta <f4 3
  confidence <f4 1
msg 11020 AOA_SSA 205 16 16
  time_usec <u8 1
  AOA <f4 1
  SSA <f4 1
msg 11030 ESC_TELEMETRY_1_TO_4 144 44 44
  voltage <u2 4
  current <u2 4
  totalcurrent <u2 4
  rpm <u2 4
  count <u2 4
  temperature u1 4
msg 11031 ESC_TELEMETRY_5_TO_8 133 44 44
  voltage <u2 4
  current <u2 4
  totalcurrent <u2 4
  rpm <u2 4
  count <u2 4
  temperature u1 4
msg 11032 ESC_TELEMETRY_9_TO_12 85 44 44
  voltage <u2 4
  current <u2 4
  totalcurrent <u2 4
  rpm <u2 4
  count <u2 4
  temperature u1 4
msg 11033 OSD_PARAM_CONFIG 195 37 37
  request_id <u4 1
  min_value <f4 1
  max_value <f4 1
  increment <f4 1
  target_system u1 1
  target_component u1 1
  osd_screen u1 1
  osd_index u1 1
  param_id S16 1
  config_type u1 1
msg 11034 OSD_PARAM_CONFIG_REPLY 79 5 5
  request_id <u4 1
  result u1 1
msg 11035 OSD_PARAM_SHOW_CONFIG 128 8 8
  request_id <u4 1
  target_system u1 1
  target_component u1 1
  osd_screen u1 1
  osd_index u1 1
msg 11036 OSD_PARAM_SHOW_CONFIG_REPLY 177 34 34
  request_id <u4 1
  min_value <f4 1
  max_value <f4 1
  increment <f4 1
  result u1 1
  param_id S16 1
  config_type u1 1
msg 11037 OBSTACLE_DISTANCE_3D 130 28 28
  time_boot_ms <u4 1
  x <f4 1
  y <f4 1
  z <f4 1
  min_distance <f4 1
  max_distance <f4 1
  obstacle_id <u2 1
  sensor_type u1 1
  frame u1 1
msg 11038 WATER_DEPTH 47 38 38
  time_boot_ms <u4 1
  lat <i4 1
  lng <i4 1
  alt <f4 1
  roll <f4 1
  pitch <f4 1
  yaw <f4 1
  distance <f4 1
  temperature <f4 1
  id u1 1
  healthy u1 1
msg 11039 MCU_STATUS 142 9 9
  MCU_temperature <i2 1
  MCU_voltage <u2 1
  MCU_voltage_min <u2 1
  MCU_voltage_max <u2 1
  id u1 1
msg 11040 ESC_TELEMETRY_13_TO_16 132 44 44
  voltage <u2 4
  current <u2 4
  totalcurrent <u2 4
  rpm <u2 4
  count <u2 4
  temperature u1 4
msg 11041 ESC_TELEMETRY_17_TO_20 208 44 44
  voltage <u2 4
  current <u2 4
  totalcurrent <u2 4
  rpm <u2 4
  count <u2 4
  temperature u1 4
msg 11042 ESC_TELEMETRY_21_TO_24 201 44 44
  voltage <u2 4
  current <u2 4
  totalcurrent <u2 4
  rpm <u2 4
  count <u2 4
  temperature u1 4
msg 11043 ESC_TELEMETRY_25_TO_28 193 44 44
  voltage <u2 4
  current <u2 4
  totalcurrent <u2 4
  rpm <u2 4
  count <u2 4
  temperature u1 4
msg 11044 ESC_TELEMETRY_29_TO_32 189 44 44
  voltage <u2 4
  current <u2 4
  totalcurrent <u2 4
  rpm <u2 4
  count <u2 4
  temperature u1 4
msg 11060 NAMED_VALUE_STRING 162 78 78
  time_boot_ms <u4 1
  name S10 1
  value S64 1
msg 12900 OPEN_DRONE_ID_BASIC_ID 114 44 44
  target_system u1 1
  target_component u1 1
  id_or_mac u1 20
  id_type u1 1
  ua_type u1 1
  uas_id u1 20
msg 12901 OPEN_DRONE_ID_LOCATION 254 59 59
  latitude <i4 1
  longitude <i4 1
  altitude_barometric <f4 1
  altitude_geodetic <f4 1
  height <f4 1
  timestamp <f4 1
  direction <u2 1
  speed_horizontal <u2 1
  speed_vertical <i2 1
  target_system u1 1
  target_component u1 1
  id_or_mac u1 20
  status u1 1
  height_reference u1 1
  horizontal_accuracy u1 1
  vertical_accuracy u1 1
  barometer_accuracy u1 1
  speed_accuracy u1 1
  timestamp_accuracy u1 1
msg 12902 OPEN_DRONE_ID_AUTHENTICATION 140 53 53
  timestamp <u4 1
  target_system u1 1
  target_component u1 1
  id_or_mac u1 20
  authentication_type u1 1
  data_page u1 1
  last_page_index u1 1
  length u1 1
  authentication_data u1 23
msg 12903 OPEN_DRONE_ID_SELF_ID 249 46 46
  target_system u1 1
  target_component u1 1
  id_or_mac u1 20
  description_type u1 1
  description S23 1
msg 12904 OPEN_DRONE_ID_SYSTEM 77 54 54
  operator_latitude <i4 1
  operator_longitude <i4 1
  area_ceiling <f4 1
  area_floor <f4 1
  operator_altitude_geo <f4 1
  timestamp <u4 1
  area_count <u2 1
  area_radius <u2 1
  target_system u1 1
  target_component u1 1
  id_or_mac u1 20
  operator_location_type u1 1
  classification_type u1 1
  category_eu u1 1
  class_eu u1 1
msg 12905 OPEN_DRONE_ID_OPERATOR_ID 49 43 43
  target_system u1 1
  target_component u1 1
  id_or_mac u1 20
  operator_id_type u1 1
  operator_id S20 1
msg 12915 OPEN_DRONE_ID_MESSAGE_PACK 94 249 249
  target_system u1 1
  target_component u1 1
  id_or_mac u1 20
  single_message_size u1 1
  msg_pack_size u1 1
  messages u1 225
msg 12918 OPEN_DRONE_ID_ARM_STATUS 139 51 51
  status u1 1
  error S50 1
msg 12919 OPEN_DRONE_ID_SYSTEM_UPDATE 7 18 18
  operator_latitude <i4 1
  operator_longitude <i4 1
  operator_altitude_geo <f4 1
  timestamp <u4 1
  target_system u1 1
  target_component u1 1
msg 12920 HYGROMETER_SENSOR 20 5 5
  temperature <i2 1
  humidity <u2 1
  id u1 1
msg 42000 ICAROUS_HEARTBEAT 227 1 1
  status u1 1
msg 42001 ICAROUS_KINEMATIC_BANDS 239 46 46
  min1 <f4 1
  max1 <f4 1
  min2 <f4 1
  max2 <f4 1
  min3 <f4 1
  max3 <f4 1
  min4 <f4 1
  max4 <f4 1
  min5 <f4 1
  max5 <f4 1
  numBands i1 1
  type1 u1 1
  type2 u1 1
  type3 u1 1
  type4 u1 1
  type5 u1 1
msg 50001 CUBEPILOT_RAW_RC 246 32 32
  rc_raw u1 32
msg 50002 HERELINK_VIDEO_STREAM_INFORMATION 181 246 246
  framerate <f4 1
  bitrate <u4 1
  resolution_h <u2 1
  resolution_v <u2 1
  rotation <u2 1
  camera_id u1 1
  status u1 1
  uri S230 1
msg 50003 HERELINK_TELEM 62 19 19
  rf_freq <u4 1
  link_bw <u4 1
  link_rate <u4 1
  snr <i2 1
  cpu_temp <i2 1
  board_temp <i2 1
  rssi u1 1
msg 50004 CUBEPILOT_FIRMWARE_UPDATE_START 240 10 10
  size <u4 1
  crc <u4 1
  target_system u1 1
  target_component u1 1
msg 50005 CUBEPILOT_FIRMWARE_UPDATE_RESP 152 6 6
  offset <u4 1
  target_system u1 1
  target_component u1 1
msg 52000 AIRLINK_AUTH 13 100 100
  login S50 1
  password S50 1
msg 52001 AIRLINK_AUTH_RESPONSE 239 1 1
  resp_type u1 1
"""


def _parse(text: str) -> tuple:
    messages: list = []
    for line in text.splitlines():
        parts = line.split()
        if not parts:
            continue
        if parts[0] == "msg":
            msg_id, name, crc_extra, base_len, full_len = parts[1:]
            messages.append((int(msg_id), name, int(crc_extra), int(base_len), int(full_len), []))
        else:
            messages[-1][5].append((parts[0], parts[1], int(parts[2])))
    return tuple((*m[:5], tuple(m[5])) for m in messages)


MESSAGES = _parse(_TABLE)
