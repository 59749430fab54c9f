# Geofence parameters (PX4 module.yaml layout; names, values and defaults as PX4's
# navigator/geofence_params.c). The fence shapes themselves are uploaded with the mission
# protocol (mission_type 1); see autopilot/vehicle/geofence.py.
module_name: geofence
parameters:
  - group: Geofence
    definitions:
      GF_ACTION:
        description:
          short: Geofence violation action
          long: >-
            What the vehicle does when it leaves the fence (the uploaded inclusion and
            exclusion shapes, GF_MAX_HOR_DIST, GF_MAX_VER_DIST), or with GF_PREDICT when it
            would leave it if it braked now. Values as PX4's: 0 None, 1 Warning only,
            2 Hold mode (the vehicle stops where it can), 3 Return mode, 4 Terminate (the
            motors stop: the vehicle falls), 5 Land mode. With any action but None, arming
            outside the fence is refused, and a reposition to a point outside it is ignored.
        type: int32
        default: 2
        min: 0
        max: 5
        unit: ""
        decimal: 0
        increment: 1
        values:
          0: None
          1: Warning
          2: Hold mode
          3: Return mode
          4: Terminate
          5: Land mode
      GF_MAX_HOR_DIST:
        description:
          short: Max horizontal distance in meters
          long: >-
            The largest horizontal distance from home before the geofence action is taken.
            Disabled if 0.
        type: float
        default: 0.0
        min: 0.0
        max: 10000.0
        unit: m
        decimal: 1
        increment: 1.0
      GF_MAX_VER_DIST:
        description:
          short: Max vertical distance in meters
          long: >-
            The largest height above home before the geofence action is taken. Disabled
            if 0.
        type: float
        default: 0.0
        min: 0.0
        max: 10000.0
        unit: m
        decimal: 1
        increment: 1.0
      GF_PREDICT:
        description:
          short: Use pre-emptive geofence triggering
          long: >-
            Check the point where the vehicle would stop if it braked now (its jerk-limited
            braking distance along its velocity, plus one 0.2 s check interval) instead of
            its position, so the action is taken before the breach. PX4's default, 0, checks
            the position.
        type: int32
        default: 0
        min: 0
        max: 1
        unit: ""
        decimal: 0
        increment: 1
        values:
          0: Disabled
          1: Enabled
