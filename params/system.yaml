# System-wide parameters (PX4 module.yaml layout).
module_name: system
parameters:
  - group: MAVLink
    definitions:
      MAV_SYS_ID:
        description:
          short: MAVLink system ID
          long: >-
            System ID this vehicle uses in every MAVLink message it sends
            and uses to recognise messages addressed to it. Every vehicle on a
            link needs its own ID; ground stations usually use 255. Read once
            at start-up, so a change takes effect after a reboot.
        type: int32
        default: 1
        min: 1
        max: 250
        unit: ""
        decimal: 0
        increment: 1
        reboot_required: true
  - group: System
    definitions:
      SYS_PARAM_VER:
        description:
          short: Version of the param schema
          long: >-
            Version of the parameter schema (the set of names, meanings and
            units declared in params/*.yaml). It is bumped whenever a change
            makes old saved parameter files invalid. It describes the
            firmware rather than the vehicle, so it is read-only, and a saved
            file with a different version is rejected on import.
        type: int32
        default: 1
        min: 1
        max: 1
        unit: ""
        decimal: 0
        increment: 1
        read_only: true
