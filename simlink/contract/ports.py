"""The UDP ports of a SITL instance, as PX4 numbers them (instance N adds N to each).

* the sim link: the simulator binds ``SIM_PORT_BASE`` (4560), the autopilot connects to it;
* the GCS link: the autopilot binds 18570 and sends to a ground station on 14550;
* the API link (MAVSDK, offboard): the autopilot binds 14580 and sends to 14540.
"""

SIM_PORT_BASE = 4560
GCS_BIND_PORT, GCS_REMOTE_PORT = 18570, 14550
API_BIND_PORT, API_REMOTE_PORT = 14580, 14540
