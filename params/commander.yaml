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
      COM_RC_LOSS_T:
        description:
          short: Manual control loss time threshold
          long: >-
            After this long without a MANUAL_CONTROL (once sticks have been received while
            armed), the manual-control-loss failsafe takes NAV_RCL_ACT. A vehicle armed
            without sticks never takes it (as PX4: manual control is then optional).
        type: float
        default: 0.5
        min: 0.0
        max: 35.0
        unit: s
        decimal: 1
        increment: 0.1
      COM_RCL_EXCEPT:
        description:
          short: Manual control loss exceptions
          long: >-
            Bitmask of the modes in which a manual control loss is ignored, as PX4's:
            1 Mission, 2 Hold (and Takeoff), 4 Offboard.
        type: int32
        default: 0
        min: 0
        max: 7
        unit: ""
        decimal: 0
        increment: 1
      COM_OF_LOSS_T:
        description:
          short: Offboard set-point loss time threshold
          long: >-
            In offboard mode, after this long without a SET_ATTITUDE_TARGET or
            SET_POSITION_TARGET_LOCAL_NED the offboard-loss failsafe triggers and
            COM_OBL_ACT is taken. Offboard mode can only be entered (or armed in) while
            set-points stream, the newest within this period and within 0.5 s (PX4's
            proof of life, a stream of at least 2 Hz). Only a message that sets something
            PX4 flies counts as a set-point.
        type: float
        default: 1.0
        min: 0.1
        max: 60.0
        unit: s
        decimal: 2
        increment: 0.1
      COM_OBL_ACT:
        description:
          short: Set offboard loss failsafe mode
          long: >-
            What the vehicle does when offboard set-points stop (after
            COM_OF_LOSS_T). Values as PX4's COM_OBL_ACT: 0 Land (at the current
            position), 1 Hold (position hold, then land after COM_FS_HOLD_T),
            2 Return (RTL: see RTL_RETURN_ALT). PX4's 3 Terminate and 4 Lockdown
            are not offered. Files saved before PX4's numbering was adopted, whose
            3 meant Land, load as 0.
        type: int32
        default: 1
        min: 0
        max: 2
        unit: ""
        decimal: 0
        increment: 1
        values:
          0: Land
          1: Hold
          2: Return
        legacy_values:
          3: 0
      COM_LOW_BAT_ACT:
        description:
          short: Battery failsafe mode
          long: >-
            Action at critical battery (BAT_CRIT_THR), values as PX4's: 0 Warning
            only, 2 Land (at critical), 3 Return at critical, land at emergency
            (BAT_EMERGEN_THR). A low battery (BAT_LOW_THR) only warns.
        type: int32
        default: 0
        min: 0
        max: 3
        unit: ""
        decimal: 0
        increment: 1
        values:
          0: Warning
          2: Land
          3: Return, land at emergency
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
      NAV_RCL_ACT:
        description:
          short: Set manual control loss failsafe mode
          long: >-
            What the vehicle does when the sticks stop (see COM_RC_LOSS_T). Values as PX4's
            NAV_RCL_ACT: 0 Disabled, 1 Hold (then land after COM_FS_HOLD_T), 2 Return (RTL),
            3 Land. PX4's 5 Terminate and 6 Disarm are not offered.
        type: int32
        default: 2
        min: 0
        max: 3
        unit: ""
        decimal: 0
        increment: 1
        values:
          0: Disabled
          1: Hold
          2: Return
          3: Land
      NAV_DLL_ACT:
        description:
          short: Set data link loss failsafe mode
          long: >-
            What the vehicle does when the ground station link is lost (see
            COM_DL_LOSS_T). Values as PX4's NAV_DLL_ACT: 0 Disabled, 1 Hold (then
            land after COM_FS_HOLD_T), 2 Return (RTL), 3 Land. PX4's 5 Terminate
            and 6 Disarm are not offered.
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
          2: Return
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
      MPC_LAND_ALT1:
        description:
          short: Altitude for 1. step of slow landing (descend)
          long: >-
            Above this height over home a landing descends at MPC_Z_VEL_MAX_DN (PX4's
            MPC_Z_V_AUTO_DN); below it the speed falls linearly to MPC_LAND_SPEED at
            MPC_LAND_ALT2.
        type: float
        default: 10.0
        min: 0.0
        max: 122.0
        unit: m
        decimal: 1
        increment: 0.5
      MPC_LAND_ALT2:
        description:
          short: Altitude for 2. step of slow landing (landing)
          long: >-
            Below this height over home a landing descends at MPC_LAND_SPEED.
        type: float
        default: 5.0
        min: 0.0
        max: 122.0
        unit: m
        decimal: 1
        increment: 0.5
      MPC_LAND_SPEED:
        description:
          short: Landing descend rate
          long: >-
            Vertical speed of a landing's last stage, below MPC_LAND_ALT2 (the altitude
            set-point moves down at this rate; faster higher up, see MPC_LAND_ALT1).
        type: float
        default: 0.7
        min: 0.2
        max: 3.0
        unit: m/s
        decimal: 1
        increment: 0.1
  - group: Return Mode
    definitions:
      RTL_RETURN_ALT:
        description:
          short: Return mode return altitude
          long: >-
            Height above home of the return flight, as PX4's: on entering Return the
            vehicle first climbs to this altitude unless it is already higher, then
            flies home at it (at MPC_XY_CRUISE), then descends to RTL_DESCEND_ALT.
            Within RTL_MIN_DIST of home the return cone (RTL_CONE_ANG) lowers it.
        type: float
        default: 60.0
        min: 0.0
        max: 500.0
        unit: m
        decimal: 1
        increment: 0.5
      RTL_MIN_DIST:
        description:
          short: Horizontal radius from return point within which special rules for return mode apply
          long: >-
            Within this distance of home, Return climbs only to the return cone's height
            (RTL_CONE_ANG) instead of RTL_RETURN_ALT; within NAV_ACC_RAD, to twice the
            distance. As PX4's RTL: the vehicle never descends before it flies home.
        type: float
        default: 10.0
        min: 0.5
        max: 10000.0
        unit: m
        decimal: 1
        increment: 0.5
      RTL_CONE_ANG:
        description:
          short: Half-angle of the return mode altitude cone
          long: >-
            The cone around home, as PX4's: within RTL_MIN_DIST the return height is the
            distance divided by tan(angle), at most RTL_RETURN_ALT and at least twice
            NAV_ACC_RAD. 0 disables the cone (always RTL_RETURN_ALT); 90 climbs only to
            what the acceptance-radius rule asks.
        type: int32
        default: 45
        min: 0
        max: 90
        unit: deg
        decimal: 0
        increment: 1
      NAV_ACC_RAD:
        description:
          short: Acceptance radius
          long: >-
            PX4's default acceptance radius; Return's cone rule uses it: within it of
            home the return height is twice the distance, and outside it at least twice
            this radius (so the vehicle never moves horizontally near the ground).
        type: float
        default: 10.0
        min: 0.05
        max: 200.0
        unit: m
        decimal: 1
        increment: 0.5
      RTL_DESCEND_ALT:
        description:
          short: Return mode loiter altitude
          long: >-
            Height above home that Return descends to once over home; there it
            waits RTL_LAND_DELAY, then lands with the land detector (disarming
            COM_DISARM_LAND after touchdown). A value above RTL_RETURN_ALT is
            capped to the return altitude, as PX4 does.
        type: float
        default: 30.0
        min: 0.5
        max: 100.0
        unit: m
        decimal: 1
        increment: 0.5
      RTL_LAND_DELAY:
        description:
          short: Return mode delay
          long: >-
            Time Return waits at RTL_DESCEND_ALT over home before it lands. 0
            lands at once; -1 waits there until another mode is selected, as PX4.
        type: float
        default: 0.0
        min: -1.0
        max: 300.0
        unit: s
        decimal: 1
        increment: 0.5
