"""The vehicle's MAVLink services: the sim link client (lockstep HIL), the GCS/API links
and their services (params, commands, streams, offboard, missions, signing, FTP NAK) and the
telemetry log.
"""
