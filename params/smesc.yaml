# SMESC online gain adaptation (SPEC §6, the paper's §3). The tuner works on log-gains and
# log-cost, so K, beta and rho are scale-free and one set serves every axis (paper Table 2).
module_name: smesc
parameters:
  - group: SMESC Autotune
    definitions:
      SMESC_EN:
        description:
          short: Enable SMESC gain adaptation
          long: >-
            1 starts an adaptation session (also MAV_CMD_DO_AUTOTUNE_ENABLE), 0 stops it and
            keeps the best gains found. Adaptation pauses while disarmed, landed, in a
            failsafe or when the axis saturates the motors. The session ends by itself after
            SMESC_N_UPD updates per axis when it is set.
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
      SMESC_AXES:
        description:
          short: Axes SMESC adapts
          long: >-
            Bitmask of the loops whose Kp/Ki/Kd are adapted: 1 roll, 2 pitch, 4 yaw,
            8 altitude.
        type: int32
        default: 15
        min: 1
        max: 15
        unit: ""
        decimal: 0
        increment: 1
      SMESC_K:
        description:
          short: SMESC adaptation gain K
          long: >-
            Log-gain step per update at full switching (0.15 = gains move up to ~16 % per
            update). Paper Table 2: 0.1. At most 0.3 (35 % per update): that is part of the
            safety envelope, since a bigger step lets one update make a loop underdamped
            enough to leave the flight envelope before its window ends (measured with
            K = 1, beta = 0.001: 22 % of 200 Monte Carlo runs left 5 +- 2 m).
        type: float
        default: 0.15
        min: 0.001
        max: 0.3
        unit: ""
        decimal: 3
        increment: 0.01
      SMESC_BETA:
        description:
          short: SMESC switching width beta
          long: >-
            Width of the sliding-mode switching in log-cost units (the period of the
            switching functions in S is 2 beta). Must exceed the noise on ln J.
            Paper Table 2: 0.05.
        type: float
        default: 0.3
        min: 0.001
        max: 2.0
        unit: ""
        decimal: 3
        increment: 0.005
      SMESC_RHO:
        description:
          short: SMESC descent rate rho
          long: >-
            How fast the target g falls, in log-cost per update (0.02 = "J should fall 2 %
            per update"). Sliding needs K |grad ln J| > rho; rho/K sets the final accuracy.
            Paper Table 2: 0.02.
        type: float
        default: 0.05
        min: 0.0001
        max: 1.0
        unit: ""
        decimal: 4
        increment: 0.005
      SMESC_EPS:
        description:
          short: SMESC boundary layer
          long: >-
            sigma(x) = sat(x / eps) applied to the switching functions: below 1 the
            phase-shifted functions become square-like, which is what lets three of them
            span every direction of the 3 gains (pure sinusoids span only a plane); above 0
            it removes the chattering of a pure sign.
        type: float
        default: 0.3
        min: 0.01
        max: 1.0
        unit: ""
        decimal: 2
        increment: 0.05
      SMESC_LAW:
        description:
          short: SMESC update law
          long: >-
            0 classic sliding-mode ESC with phase-shifted periodic switching (SPEC §6).
            1 the paper's literal eq. (20), theta_dot = K sat(S/beta) on every gain, kept to
            show in experiments that it cannot optimize.
        type: int32
        default: 0
        min: 0
        max: 1
        unit: ""
        decimal: 0
        increment: 1
        values:
          0: Classic SM-ESC
          1: Paper eq. (20)
      SMESC_WIN_T:
        description:
          short: SMESC evaluation window
          long: >-
            Length of one excitation period. After each gain change one window is flown to
            let the change settle, the next one is measured: its normalized ISE (eq. 15) is
            the cost J of the update.
        type: float
        default: 1.0
        min: 0.5
        max: 20.0
        unit: s
        decimal: 1
        increment: 0.5
      SMESC_WIN_YAW:
        description:
          short: SMESC yaw evaluation window
          long: >-
            Length of one yaw window (as SMESC_WIN_ALT for altitude). Longer than
            SMESC_WIN_T: yaw torque comes only from rotor drag, so the yaw loop is slower
            than roll and pitch and needs longer to settle within its window.
        type: float
        default: 1.5
        min: 0.5
        max: 20.0
        unit: s
        decimal: 1
        increment: 0.5
      SMESC_WIN_ALT:
        description:
          short: SMESC altitude evaluation window
          long: >-
            Length of one altitude window. With SMESC_ALT_SHAPE = 1 (the default) a window
            is one climb and return: the climb of SMESC_EXC_ALT is held and scored for its
            first half, the ramp back fills the next five twelfths and the vehicle rests for
            the last twelfth; with 0, the set-point steps by SMESC_EXC_ALT at the window's
            start and the whole window is scored. Keep it a whole multiple of SMESC_WIN_YAW,
            and both multiples of SMESC_WIN_T / 2, so that the climbs and the ramps' ends
            fall on roll or pitch steps, outside the roll/pitch windows' tails (the climb
            steps one SMESC_WIN_T after a yaw step).
        type: float
        default: 6.0
        min: 0.5
        max: 20.0
        unit: s
        decimal: 1
        increment: 0.5
      SMESC_EXC_ATT:
        description:
          short: SMESC attitude excitation
          long: >-
            Size of the excitation steps SMESC adds to the roll/pitch set-points: the
            set-point sits at +A/2 in odd windows and -A/2 in even ones (a zero-mean square
            wave of period 2 SMESC_WIN_T, one step per window), as PX4's autotune injects
            steps. The error is divided by it, so J is dimensionless.
        type: float
        default: 5.0
        min: 0.5
        max: 20.0
        unit: deg
        decimal: 1
        increment: 0.5
      SMESC_EXC_YAW:
        description:
          short: SMESC yaw excitation
          long: >-
            Size of the excitation steps added to the yaw set-point (as SMESC_EXC_ATT).
            10 deg: over 200 random yaw gain sets, the cost of the session's 1.5 s yaw
            windows ranks them most like the ISE of the paper-step-nodist evaluation
            among 5-30 deg steps (python -m tools.yaw_step_size); larger steps saturate
            the yaw torque, whose authority comes from rotor drag only, and the
            windows then prefer gains the evaluation does not.
        type: float
        default: 10.0
        min: 0.5
        max: 30.0
        unit: deg
        decimal: 1
        increment: 0.5
      SMESC_EXC_ALT:
        description:
          short: SMESC altitude excitation
          long: >-
            Size of the altitude excitation: the climb of each window (SMESC_ALT_SHAPE = 1),
            or the step between +-A/2 around the hover altitude (0). Large on purpose: a
            climb of a few metres is limited by ALT_ACC_MAX, and the gains that are best for
            a small step are underdamped for a large one (the altitude Kd the windows prefer
            at Kp 20: 5 with 1.5 m steps, 6 with 3 m, 7 with 4 m, 8 with 5 m, as the 5 m
            climb of paper-step-nodist does; python -m tools.altitude_step_size). 4 m climbs
            end 180 s of tuning at 1.00x PSO's ISE there (1.5 m steps: 1.09x). The session
            scales it down from the measured thrust-to-weight ratio (a vehicle that cannot
            brake a descent as fast as ALT_ACC_MAX gets smaller climbs) and reverts gains
            whose climb overshoots by more than a quarter of it.
        type: float
        default: 4.0
        min: 0.05
        max: 5.0
        unit: m
        decimal: 2
        increment: 0.05
      SMESC_ALT_SHAPE:
        description:
          short: SMESC altitude excitation shape
          long: >-
            1 (default), climb and return: each altitude window opens with a climb of
            SMESC_EXC_ALT from the altitude the vehicle holds, held and scored for the first
            half of SMESC_WIN_ALT; the set-point then ramps back down (its rate fed forward)
            and rests for the last twelfth before the next climb. A climb is braked by
            gravity and a ramp descent needs little braking, so the steps can be as large
            as the climbs the gains are for, and the vehicle never goes below the altitude
            it was set to hold. 0, steps: the set-point flips between +-A/2 around the
            hover altitude at every window, and every window is scored (as the attitude
            axes are).
        type: int32
        default: 1
        min: 0
        max: 1
        unit: ""
        decimal: 0
        increment: 1
        values:
          0: Steps of +-A/2
          1: Climb and return
      SMESC_N_UPD:
        description:
          short: SMESC update cap
          long: >-
            0 (default) adapts for as long as the session runs (until SMESC_EN = 0, the
            autotune command stops it, or the flight ends). Above 0, the session ends by
            itself once every axis has had this many gain updates, keeping the best gains.
        type: int32
        default: 0
        min: 0
        max: 1000
        unit: ""
        decimal: 0
        increment: 1
      SMESC_SPAN:
        description:
          short: SMESC gain span
          long: >-
            Adapted gains stay within [initial / span, initial x span], and always inside
            each gain's own param min/max.
        type: float
        default: 30.0
        min: 1.1
        max: 100.0
        unit: ""
        decimal: 1
        increment: 0.5
      SMESC_DIV_RAT:
        description:
          short: SMESC divergence guard
          long: >-
            A window costing more than this many times the best cost seen reverts the axis
            to its best gains.
        type: float
        default: 2.0
        min: 1.05
        max: 100.0
        unit: ""
        decimal: 2
        increment: 0.1
