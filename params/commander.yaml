# Commander, navigator and failsafe parameters (PX4 module.yaml layout; the names and
# meanings follow PX4's commander/navigator params where PX4 has one).
# Every timeout is measured in simulated time (the simulator's time_usec), never wall clock.
module_name: commander
parameters:
  - group: Commander
    definitions:
      COM_DL_LOSS_T:
        description:
          short: GCS link loss time threshold
          long: >-
            After this long without a HEARTBEAT from any ground station (once one
            has been seen), the data-link-loss failsafe triggers and NAV_DLL_ACT
            is taken.
        type: float
        default: 10.0
        min: 1.0
        max: 300.0
        unit: s
        decimal: 1
        increment: 0.5
      COM_OF_LOSS_T:
        description:
          short: Offboard set-point loss time threshold
          long: >-
            In offboard mode, after this long without a SET_ATTITUDE_TARGET or
            SET_POSITION_TARGET_LOCAL_NED the offboard-loss failsafe triggers and
            COM_OBL_ACT is taken. Offboard mode can only be entered while set-points
            are arriving within this period.
        type: float
        default: 1.0
        min: 0.1
        max: 60.0
        unit: s
        decimal: 2
        increment: 0.1
      COM_OBL_ACT:
        description:
          short: Offboard loss failsafe action
          long: >-
            What the vehicle does when offboard set-points stop. 1 Hold (position
            hold at the current point, then land after COM_FS_HOLD_T), 3 Land.
        type: int32
        default: 1
        min: 1
        max: 3
        unit: ""
        decimal: 0
        increment: 1
        values:
          1: Hold
          3: Land
      COM_FS_HOLD_T:
        description:
          short: Failsafe hold time before landing
          long: >-
            A failsafe that holds position (NAV_DLL_ACT = 1 or COM_OBL_ACT = 1) lands
            the vehicle if the cause has not cleared after this long.
        type: float
        default: 5.0
        min: 0.0
        max: 600.0
        unit: s
        decimal: 1
        increment: 0.5
      COM_DISARM_LAND:
        description:
          short: Time-out for auto disarm after landing
          long: >-
            The vehicle disarms this long after the land detector reports it on
            the ground.
        type: float
        default: 1.0
        min: 0.1
        max: 20.0
        unit: s
        decimal: 1
        increment: 0.1
  - group: Mission
    definitions:
      NAV_DLL_ACT:
        description:
          short: Set data link loss failsafe mode
          long: >-
            What the vehicle does when the ground station link is lost (see
            COM_DL_LOSS_T). 0 Disabled, 1 Hold (then land after COM_FS_HOLD_T),
            3 Land. Values as PX4's NAV_DLL_ACT; 2 (Return) is not supported.
        type: int32
        default: 1
        min: 0
        max: 3
        unit: ""
        decimal: 0
        increment: 1
        values:
          0: Disabled
          1: Hold
          3: Land
      MIS_TAKEOFF_ALT:
        description:
          short: Take-off altitude
          long: >-
            Altitude above home that MAV_CMD_NAV_TAKEOFF climbs to when its
            altitude parameter is NaN (as MAVSDK sends it), and the minimum take-off
            altitude: a lower requested altitude is raised to it, as PX4's navigator does.
        type: float
        default: 2.5
        min: 0.5
        max: 100.0
        unit: m
        decimal: 1
        increment: 0.5
      MPC_LAND_SPEED:
        description:
          short: Landing descend rate
          long: >-
            Vertical speed of the LAND mode's descent (the altitude set-point moves
            down at this rate).
        type: float
        default: 0.7
        min: 0.2
        max: 3.0
        unit: m/s
        decimal: 1
        increment: 0.1
