"""MAVLink FTP: every request is answered with a NAK (ERR_FAIL), so a ground station that
probes for FTP (QGroundControl, MAVSDK) gives up at once instead of timing out.
"""

from __future__ import annotations

import struct


class FtpService:
    """Mixed into :class:`autopilot.mavlink.gcs_link.GroundLinks`, whose state it uses."""

    def _ftp_nak(self, endpoint, msg, addr) -> None:
        """No FTP server: NAK every request (error 1 FAIL) so clients fall back at once."""
        payload = bytes(msg.payload)
        if len(payload) < 12:
            return
        seq = struct.unpack_from("<H", payload, 0)[0]
        session = payload[2]
        opcode = payload[3]
        reply = bytearray(251)
        struct.pack_into("<HBBBBB", reply, 0, (seq + 1) & 0xFFFF, session, 129, 1, opcode, 0)
        reply[12] = 1     # ERR_FAIL: the protocol is not supported here
        endpoint.send(self.mav.file_transfer_protocol_encode(0, msg.get_srcSystem(),
                                                             msg.get_srcComponent(), reply), addr)
