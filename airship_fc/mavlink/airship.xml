<?xml version="1.0"?>
<!-- airship_fc MAVLink dialect: common.xml plus the messages a fully actuated airship's
     wrench-level controller needs. Message ids 44000-44009 are outside every range used by
     common.xml and ardupilotmega.xml (checked by tests/test_mavlink_dialect.py).
     Frames: positions local NED (m) about the vehicle's origin, velocities, rates and
     wrenches body FRD (MAV_FRAME_BODY_FRD); angles rad; times us. docs/mavlink.md. -->
<mavlink>
  <include>development.xml</include>
  <version>3</version>
  <dialect>44</dialect>
  <enums>
    <enum name="AIRSHIP_MODE">
      <description>Modes of the airship_fc control service (HEARTBEAT.custom_mode, MAV_CMD_DO_SET_MODE param2). Numbered as ArduPilot Blimp numbers its custom modes, so that ground stations name them for a MAV_TYPE_AIRSHIP vehicle (pymavlink's mode_mapping_blimp: 1 MANUAL, 3 LOITER, 5 AUTO, 6 HOLD).</description>
      <entry value="1" name="AIRSHIP_MODE_STANDBY"><description>Running, sending no setpoints: the airship is its autopilot's or pilot's (Blimp MANUAL).</description></entry>
      <entry value="3" name="AIRSHIP_MODE_LOITER"><description>Observer and law running, holding station where the airship was when the mode began (Blimp LOITER).</description></entry>
      <entry value="5" name="AIRSHIP_MODE_TRACKING"><description>Observer and law running, setpoints sent every control period: the mission if one is loaded, else the scenario's reference, is flown (Blimp AUTO).</description></entry>
      <entry value="6" name="AIRSHIP_MODE_FAILSAFE"><description>Stale or invalid state: the documented safe setpoint (zero wrench) is sent until valid state returns (Blimp HOLD: stop moving).</description></entry>
    </enum>
    <enum name="AIRSHIP_FAILSAFE_FLAGS" bitmask="true">
      <description>Why the service is (or was last) in failsafe.</description>
      <entry value="1" name="AIRSHIP_FAILSAFE_STATE_STALE"><description>No valid state for more than the configured number of periods.</description></entry>
      <entry value="2" name="AIRSHIP_FAILSAFE_STATE_INVALID"><description>The last state received was rejected (non-finite, out of range).</description></entry>
      <entry value="4" name="AIRSHIP_FAILSAFE_BOUND_VIOLATION"><description>A tracking error reached its prescribed bound.</description></entry>
      <entry value="8" name="AIRSHIP_FAILSAFE_COMMAND_FAULT"><description>The law produced a non-finite wrench (zero sent instead).</description></entry>
    </enum>
    <enum name="AIRSHIP_LAW">
      <entry value="0" name="AIRSHIP_LAW_FTSS"><description>Fixed-time synchronized backstepping law (the paper's).</description></entry>
      <entry value="1" name="AIRSHIP_LAW_FT"><description>Finite-time baseline.</description></entry>
      <entry value="2" name="AIRSHIP_LAW_SM"><description>Sliding-mode baseline.</description></entry>
      <entry value="3" name="AIRSHIP_LAW_PID"><description>Cascaded PID baseline (position, velocity, wrench; after ArduPilot Blimp's loiter controller).</description></entry>
      <entry value="4" name="AIRSHIP_LAW_MPC"><description>Constrained model-predictive law (the actuators' limits as constraints).</description></entry>
    </enum>
  </enums>
  <messages>
    <message id="44000" name="AIRSHIP_WRENCH_SETPOINT">
      <description>6-DOF force/torque setpoint in the body FRD frame, held by the vehicle until the next one (zero-order hold).</description>
      <field type="uint64_t" name="time_usec" units="us">Timestamp: simulation time in lockstep, else time since the sender booted.</field>
      <field type="uint32_t" name="step">Step counter of the state this setpoint answers (lockstep handshake: the step of AIRSHIP_STATE / ODOMETRY time_usec / control period).</field>
      <field type="uint8_t" name="target_system">System ID of the vehicle.</field>
      <field type="uint8_t" name="target_component">Component ID of the vehicle.</field>
      <field type="uint8_t" name="frame" enum="MAV_FRAME">Frame of force and torque: MAV_FRAME_BODY_FRD (12).</field>
      <field type="uint16_t" name="valid_mask">Bit i set: component i of [force_x, force_y, force_z, torque_x, torque_y, torque_z] is valid; 0: no setpoint (vehicle applies zero).</field>
      <field type="double[3]" name="force" units="N">Force along body FRD x, y, z.</field>
      <field type="double[3]" name="torque" units="N.m">Torque about body FRD x, y, z.</field>
    </message>
    <message id="44001" name="AIRSHIP_STATE">
      <description>Full-precision vehicle state (SITL truth channel; exact in lockstep, where ODOMETRY's float32 is not).</description>
      <field type="uint64_t" name="time_usec" units="us">Simulation time.</field>
      <field type="uint32_t" name="step">Simulation step counter (control periods since start).</field>
      <field type="double[3]" name="position_ned" units="m">Position in local NED about the vehicle's origin.</field>
      <field type="double[3]" name="attitude" units="rad">Roll, pitch, yaw (ZYX Euler angles, body FRD relative to NED).</field>
      <field type="double[3]" name="velocity_frd" units="m/s">Velocity in body FRD axes.</field>
      <field type="double[3]" name="rates_frd" units="rad/s">Angular rates about body FRD axes.</field>
    </message>
    <message id="44002" name="AIRSHIP_CONTROL_STATUS">
      <description>What the airship_fc control service is doing: mode, health, errors against bounds, disturbance estimate.</description>
      <field type="uint64_t" name="time_usec" units="us">Controller time (reference trajectory time).</field>
      <field type="uint32_t" name="step">Control step of this status.</field>
      <field type="uint8_t" name="mode" enum="AIRSHIP_MODE">Current mode.</field>
      <field type="uint16_t" name="failsafe_flags" enum="AIRSHIP_FAILSAFE_FLAGS" display="bitmask">Active failsafe reasons.</field>
      <field type="uint8_t" name="law" enum="AIRSHIP_LAW">Control law in use.</field>
      <field type="float[6]" name="tracking_error" units="m">e1 = y - y_c: NED position error (m), roll/pitch/yaw error (rad).</field>
      <field type="float[6]" name="error_bound" units="m">Prescribed bound per component (m, m, m, rad, rad, rad).</field>
      <field type="float" name="normalized_error_max">max_i |e1_i| / bound_i (below 1 inside the bounds).</field>
      <field type="float[6]" name="disturbance_estimate" units="N">Observer estimate of the disturbance wrench, body FRD (N, N, N, N.m, N.m, N.m).</field>
      <field type="uint32_t" name="overruns">Control periods whose deadline was missed since start.</field>
      <field type="uint32_t" name="frames_rejected">Received frames rejected (wrong sender, malformed, non-finite) since start.</field>
      <field type="float" name="state_age" units="s">Age of the newest valid state; NaN before any state.</field>
      <extensions/>
      <field type="uint8_t" name="allocation_unmet" display="bitmask">Bit i set: the control allocation could not meet wrench component i (force x, y, z, torque x, y, z) this period.</field>
      <field type="uint16_t" name="actuators_failed" display="bitmask">Bit j set: actuator j of the vehicle's actuator set (docs/model.md, in its order) is declared failed (lost or stuck).</field>
    </message>
    <message id="44003" name="AIRSHIP_SIM_STEP">
      <description>Lockstep simulator with sensors: every sensor output delivered at step `step` (ATTITUDE, LOCAL_POSITION_NED, ...) has been sent; the controller answers with the AIRSHIP_WRENCH_SETPOINT of this step. Re-sent, with the outputs, until it is answered.</description>
      <field type="uint64_t" name="time_usec" units="us">Simulation time of the step.</field>
      <field type="uint32_t" name="step">Simulation step counter (control periods since start).</field>
      <field type="uint8_t" name="outputs">Number of sensor output messages sent for this step (a receiver that counts fewer lost some).</field>
    </message>
    <message id="44004" name="AIRSHIP_ACTUATOR_SETPOINT">
      <description>Actuator commands of the control allocation, in the order of the vehicle's actuator set (docs/model.md: per propeller its thrust in N and, if vectored, its tilt in rad; per fin its deflection in rad). Held by the vehicle until the next one. Lockstep: answers the state of `step`, as AIRSHIP_WRENCH_SETPOINT.</description>
      <field type="uint64_t" name="time_usec" units="us">Timestamp: simulation time in lockstep, else time since the sender booted.</field>
      <field type="uint32_t" name="step">Step counter of the state this setpoint answers.</field>
      <field type="uint8_t" name="target_system">System ID of the vehicle.</field>
      <field type="uint8_t" name="target_component">Component ID of the vehicle.</field>
      <field type="uint8_t" name="count">Number of commands used (the rest are 0).</field>
      <field type="double[16]" name="commands">Commands in SI units (N, rad), in the actuator set's order (double: the vehicle applies exactly what was allocated, so that a lockstep flight over MAVLink is the in-process one to the bit).</field>
      <field type="uint8_t" name="unmet" display="bitmask">Bit i set: the allocation could not meet wrench component i (force x, y, z, torque x, y, z).</field>
    </message>
    <message id="44005" name="AIRSHIP_AIR_DATA">
      <description>Air data unit output: the velocity of the vehicle relative to the air mass, in body FRD axes (a 3-axis ultrasonic anemometer). Stamped with the instant measured.</description>
      <field type="uint32_t" name="time_boot_ms" units="ms">Instant measured (vehicle clock).</field>
      <field type="float[3]" name="velocity_frd" units="m/s">Air-relative velocity along body FRD x, y, z.</field>
    </message>
  </messages>
</mavlink>
