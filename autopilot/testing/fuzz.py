"""Seeded MAVLink fuzz datagrams for every port of the vehicle (SITL tests, tools/fuzz_links.py).

:class:`FuzzGenerator` ``.datagram(port)`` returns ``(kind, bytes)`` for one of the ports

* ``"gcs"`` / ``"api"`` — the autopilot's ground links: a corpus of valid-CRC frames with absurd
  contents, built with pymavlink's ``<msg>_encode(...).pack(mav)`` for every message the vehicle
  handles (NaN / inf / huge values, out-of-range enums, wrong target ids, unknown names), and
  mutations of them (truncated, concatenated, bit-flipped, zero / huge / stale lengths,
  MAVLink 1, bogus signatures, bad incompat flags, random payloads with a valid CRC), plus raw
  garbage (random bytes, start markers, empty and 64 KiB datagrams);
* ``"ap-sim"`` — the autopilot's sim-link socket: sim frames (HIL_STATE_QUATERNION + HIL_SENSOR)
  with absurd times and NaN fields, from an address that is not the simulator's;
* ``"sim"`` — the simulator's port: HEARTBEATs (attempts to take the lockstep over) and
  HIL_ACTUATOR_CONTROLS with NaN controls, stamped near the current step when a time hint is given.

"Absurd" means a correct vehicle must drop or refuse it without any change: the corpus never
holds a legitimate command addressed to the vehicle (a LAND is only ever sent to another system,
for instance). Mutations and random payloads may decode, by chance, to something that is
addressed to the vehicle and acts; :meth:`FuzzGenerator.is_inert` parses every such datagram
with pymavlink, as the vehicle does, and the generator draws again when it is not inert.
"""

from __future__ import annotations

import random
import struct
from collections import Counter

from fastcrc.crc16 import mcrf4xx
from pymavlink.dialects.v20 import common as mavlink

from params.mavlink_codec import decode_mavlink_value
from params.schema import ParamError, ParamSchema
from params.store import ParamStore
from simlink.contract.px4 import mode_from_px4
from simlink.contract.wire import HilActuatorControls, HilSensor, HilStateQuaternion, Mavlink2Encoder

NAN, INF = float("nan"), float("inf")
PORTS = ("gcs", "api", "ap-sim", "sim")
# what GroundLinks._command acts on (anything else is answered UNSUPPORTED)
HANDLED_COMMANDS = (400, 22, 21, 176, 511, 512, 520, 212)
EFFECTIVE_KINDS = ("PARAM_SET", "COMMAND_LONG", "SET_MODE")


def _frame_v2(msg_id: int, payload: bytes, seq: int = 0, sysid: int = 255, compid: int = 190,
              incompat: int = 0, signature: bytes = b"") -> bytes:
    """A MAVLink 2 frame with a correct CRC for any payload length (0..255)."""
    header = struct.pack("<BBBBBBBHB", 0xFD, len(payload), incompat, 0, seq, sysid, compid,
                         msg_id & 0xFFFF, msg_id >> 16)
    crc = mcrf4xx(header[1:] + payload + bytes([mavlink.mavlink_map[msg_id].crc_extra]), 0xFFFF)
    return header + payload + struct.pack("<H", crc) + signature


class FuzzGenerator:
    """Seeded fuzz datagrams; ``counts`` tallies what was generated, by (port, kind)."""

    def __init__(self, seed: int, system_id: int = 1):
        self.rng = random.Random(seed)
        self.system_id = system_id
        self.mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        self.store = ParamStore(ParamSchema.load())    # the vehicle's validation, to classify
        self.counts: Counter = Counter()
        self.redrawn = 0
        self.ground_corpus = self._ground_corpus()
        self._by_kind: dict[str, list[bytes]] = {}
        for name, frame in self.ground_corpus:       # drawn by message first: PARAM_SET has
            self._by_kind.setdefault(name, []).append(frame)   # most entries, not most weight
        self._kinds = sorted(self._by_kind)
        self._trusted = {self._content(msg) for _, frame in self.ground_corpus
                         for msg in self._parse(frame)}
        self.sim_encoder = Mavlink2Encoder(system_id, 0)
        self.ap_encoder = Mavlink2Encoder(system_id, 1)

    # -- the corpus: valid CRC, absurd contents ---------------------------------------------
    def _pack(self, msg, mavlink1: bool = False) -> bytes:
        return msg.pack(self.mav, force_mavlink1=mavlink1)

    def _ground_corpus(self) -> list[tuple[str, bytes]]:
        m, me = self.mav, self.system_id
        wrong = ((me + 1, 1), (me, 2), (200, 0), (255, 255))     # other systems / components
        corpus: list[tuple[str, object]] = []
        add = lambda name, msg: corpus.append((name, msg))      # noqa: E731
        absurd_floats = (NAN, INF, -INF, 1e30, -1e30, 3.4e38)
        for defn in self.store.schema:
            name = defn.name.encode()
            for value in absurd_floats:                  # FLOAT: out of range; INT32: bytewise too
                add("PARAM_SET", m.param_set_encode(me, 1, name, value, int(defn.type)))
            add("PARAM_SET", m.param_set_encode(me, 1, name, 1.0, 200))       # bad MAV_PARAM_TYPE
            other = 6 if int(defn.type) == 9 else 9                              # type mismatch
            add("PARAM_SET", m.param_set_encode(me, 1, name, defn.default, other))
            for ts, tc in wrong:                          # a valid value, but not for us
                add("PARAM_SET", m.param_set_encode(ts, tc, name, defn.default, int(defn.type)))
        for name in (b"", b"NO_SUCH_PARAM", b"\xff" * 16, b"ALT_KP_", b"alt_kp", b"ALT KP"):
            add("PARAM_SET", m.param_set_encode(me, 1, name, 1.0, 9))
        for index in (-32768, -2, len(self.store.schema), 1000, 32767):
            add("PARAM_REQUEST_READ", m.param_request_read_encode(me, 1, b"\xfe\xff", index))
        add("PARAM_REQUEST_READ", m.param_request_read_encode(me, 1, b"NO_SUCH_PARAM", -1))
        for ts, tc in wrong:
            add("PARAM_REQUEST_LIST", m.param_request_list_encode(ts, tc))
            add("PARAM_REQUEST_READ", m.param_request_read_encode(ts, tc, b"ALT_KP", -1))
        # COMMAND_LONG: every command the vehicle handles, with NaN / inf / huge params
        for cmd in HANDLED_COMMANDS:
            for ts, tc in wrong:                          # the real command, to someone else
                add("COMMAND_LONG", m.command_long_encode(ts, tc, cmd, 0, 0, 0, 0, 0, 0, 0, 0))
            if cmd == 21:
                continue   # LAND with NaN params is a valid "land here" (MAVLink): only to others
            # (TAKEOFF with a non-finite altitude means MIS_TAKEOFF_ALT, as PX4: 2.5 m, where
            # the fuzzed vehicle already holds; accepted and harmless)
            for value in (NAN, INF, -INF, 1e9):
                add("COMMAND_LONG", m.command_long_encode(me, 1, cmd, 255, *([value] * 7)))
        add("COMMAND_LONG", m.command_long_encode(me, 1, 400, 0, NAN, 21196, 0, 0, 0, 0, 0))
        add("COMMAND_LONG", m.command_long_encode(me, 1, 400, 0, 1e9, 21196, 0, 0, 0, 0, 0))
        add("COMMAND_LONG", m.command_long_encode(me, 1, 400, 0, -7, 21196, 0, 0, 0, 0, 0))
        add("COMMAND_LONG", m.command_long_encode(me, 1, 176, 0, 1, 1e9, 1e9, 0, 0, 0, 0))
        add("COMMAND_LONG", m.command_long_encode(me, 1, 176, 0, 1, 200, 200, 0, 0, 0, 0))
        add("COMMAND_LONG", m.command_long_encode(me, 1, 176, 0, 1, -1, 3, 0, 0, 0, 0))
        add("COMMAND_LONG", m.command_long_encode(me, 1, 511, 0, 99999, 1000, 0, 0, 0, 0, 0))
        add("COMMAND_LONG", m.command_long_encode(me, 1, 512, 0, 99999, 0, 0, 0, 0, 0, 0))
        add("COMMAND_LONG", m.command_long_encode(me, 1, 212, 0, 1, 1e9, 0, 0, 0, 0, 0))
        add("COMMAND_LONG", m.command_long_encode(me, 1, 22, 0, 0, 0, 0, 0, 0, 0, 1e9))
        for cmd in (0, 1, 65535, 31000, 246):            # unknown, or reboot (not supported)
            add("COMMAND_LONG", m.command_long_encode(me, 1, cmd, 0, *([NAN] * 7)))
        add("COMMAND_INT", m.command_int_encode(me, 1, 255, 176, 0, 0, NAN, NAN, NAN, NAN,
                                                2**31 - 1, -2**31, NAN))
        # SET_MODE: unknown custom modes, no custom flag, other systems
        for base, custom in ((1, 0xFFFFFFFF), (1, 0), (1, 0x12345678), (0, 4 << 16 | 6 << 24),
                             (255, 0x7F7F0000)):
            add("SET_MODE", m.set_mode_encode(me, base, custom))
        add("SET_MODE", m.set_mode_encode(me + 1, 1, 4 << 16 | 6 << 24))
        # offboard set-points: invalid quaternions and thrusts, non-finite or huge positions
        quats = ((NAN, 0, 0, 0), (0, 0, 0, 0), (1e9, 0, 0, 0), (INF, INF, INF, INF), (2, 0, 0, 0))
        for q in quats:
            add("SET_ATTITUDE_TARGET", m.set_attitude_target_encode(0, me, 1, 0, q, NAN, NAN, NAN, 0.5))
        for thrust in (1e9, -1, NAN, INF):
            add("SET_ATTITUDE_TARGET", m.set_attitude_target_encode(0, me, 1, 0, (1, 0, 0, 0),
                                                                    0, 0, 0, thrust))
        for values in ((NAN,) * 3, (INF, -INF, NAN), (1e38, -1e38, 1e38)):
            add("SET_POSITION_TARGET_LOCAL_NED", m.set_position_target_local_ned_encode(
                0, me, 1, mavlink.MAV_FRAME_LOCAL_NED, 0, *values, NAN, NAN, NAN, NAN, NAN, NAN,
                NAN, NAN))
        for frame in (0, 200, 255):
            add("SET_POSITION_TARGET_LOCAL_NED", m.set_position_target_local_ned_encode(
                0, me, 1, frame, 0, 1, 1, -3, 0, 0, 0, 0, 0, 0, 0, 0))
        # signing setup without an authenticated link, FTP with nonsense, missions (unsupported)
        add("SETUP_SIGNING", m.setup_signing_encode(me, 1, bytes(range(32)), 2**63))
        add("SETUP_SIGNING", m.setup_signing_encode(me, 1, bytes(32), 0))
        for payload in (bytes(251), b"\xff" * 251, bytes(range(251))):
            add("FILE_TRANSFER_PROTOCOL", m.file_transfer_protocol_encode(255, me, 1, payload))
        # the log protocol: unknown ids, offsets and counts at their limits, a download cut off
        add("LOG_REQUEST_LIST", m.log_request_list_encode(me, 1, 65535, 0))
        add("LOG_REQUEST_DATA", m.log_request_data_encode(me, 1, 65535, 2**32 - 1, 2**32 - 1))
        add("LOG_REQUEST_DATA", m.log_request_data_encode(me, 1, 0, 2**32 - 90, 2**32 - 1))
        add("LOG_REQUEST_DATA", m.log_request_data_encode(me, 1, 0, 0, 2**32 - 1))
        add("LOG_REQUEST_END", m.log_request_end_encode(me, 1))
        add("MISSION_COUNT", m.mission_count_encode(me, 1, 65535, 255))
        add("MISSION_ITEM_INT", m.mission_item_int_encode(me, 1, 65535, 200, 16, 9, 9, NAN, NAN,
                                                          NAN, NAN, 2**31 - 1, -2**31, NAN, 255))
        add("MISSION_REQUEST_LIST", m.mission_request_list_encode(me, 1, 255))
        add("MISSION_CLEAR_ALL", m.mission_clear_all_encode(me, 1, 255))
        add("MISSION_SET_CURRENT", m.mission_set_current_encode(me, 1, 65535))
        add("MANUAL_CONTROL", m.manual_control_encode(me, -32768, 32767, -32768, 32767, 65535))
        add("HEARTBEAT", m.heartbeat_encode(255, 255, 255, 0xFFFFFFFF, 255, 255))
        add("HEARTBEAT", m.heartbeat_encode(mavlink.MAV_TYPE_GCS, 8, 0, 0, 0, 3))
        add("HIL_ACTUATOR_CONTROLS", m.hil_actuator_controls_encode(0, [NAN] * 16, 128, 1))
        out = []
        for name, msg in corpus:
            out.append((name, self._pack(msg)))
            if msg.id < 256:
                out.append((name, self._pack(msg, mavlink1=True)))
        return out

    # -- classification --------------------------------------------------------------------
    @staticmethod
    def _parse(datagram: bytes) -> list:
        """As the vehicle parses one datagram: pymavlink, robust, a fresh buffer."""
        parser = mavlink.MAVLink(None)
        parser.robust_parsing = True
        try:
            return [m for m in parser.parse_buffer(datagram) or [] if m.get_type() != "BAD_DATA"]
        except Exception:
            return []

    @staticmethod
    def _content(msg) -> str:
        return repr(sorted(msg.to_dict().items()))

    def _for_us(self, msg) -> bool:
        return (getattr(msg, "target_system", 0) in (0, self.system_id)
                and getattr(msg, "target_component", 0) in (0, 1))

    def effective(self, msg) -> bool:
        """Could this decoded message legitimately change the vehicle? (conservative)"""
        kind = msg.get_type()
        if kind not in EFFECTIVE_KINDS or not self._for_us(msg):
            return False
        if kind == "PARAM_SET":
            name = msg.param_id.rstrip("\x00")
            if name not in self.store.schema:
                return False
            try:
                defn = self.store.schema[name]
                self.store.validate(name, decode_mavlink_value(defn, msg.param_value, msg.param_type),
                                    msg.param_type)
            except (ParamError, ValueError, OverflowError):
                return False
            return True
        if kind == "SET_MODE":
            return bool(msg.base_mode & 1) and mode_from_px4(msg.custom_mode) is not None
        return msg.command in HANDLED_COMMANDS

    def is_inert(self, datagram: bytes) -> bool:
        """Parsed as the vehicle parses it, every message in the datagram is a corpus message
        (same contents) or one that cannot act (:meth:`effective`)."""
        return not any(self._content(msg) not in self._trusted and self.effective(msg)
                       for msg in self._parse(datagram))

    # -- datagrams ---------------------------------------------------------------------------
    def _garbage(self) -> bytes:
        rng = self.rng
        roll = rng.random()
        if roll < 0.01:
            return b""
        if roll < 0.015:
            return rng.randbytes(rng.choice((8192, 65507)))
        size = rng.choice((rng.randint(1, 16), rng.randint(16, 300), rng.randint(300, 1500)))
        data = bytearray(rng.randbytes(size))
        if rng.random() < 0.5:        # start markers everywhere: every offset a candidate frame
            for _ in range(rng.randint(1, max(1, size // 4))):
                data[rng.randrange(size)] = rng.choice((0xFD, 0xFE))
        return bytes(data)

    def _random_valid_crc(self) -> bytes:
        """A random payload (0..255 bytes) with a correct CRC for a message id the vehicle
        handles (or any known id): every field absurd, the frame well formed."""
        rng = self.rng
        ids = (0, 11, 20, 21, 23, 76, 75, 82, 84, 110, 256, 44, 73, 69, 93, 107, 115)
        msg_id = rng.choice(ids) if rng.random() < 0.8 else rng.choice(list(mavlink.mavlink_map))
        length = rng.choice((0, 1, rng.randint(0, 255), 255))
        return _frame_v2(msg_id, rng.randbytes(length), rng.randrange(256), rng.randrange(256),
                         rng.randrange(256))

    def _mutate(self, frame: bytes) -> tuple[str, bytes]:
        rng = self.rng
        v2 = frame[0] == 0xFD
        roll = rng.randrange(9)
        if roll == 0:
            return "truncated", frame[:rng.randint(1, len(frame) - 1)]
        if roll == 1:
            # 1-3 bit flips past the length / flags / msg id bytes: CRC-16/MCRF4XX catches them all
            data = bytearray(frame)
            first = 10 if v2 else 6
            for _ in range(rng.randint(1, 3)):
                data[rng.randrange(first, len(data))] ^= 1 << rng.randrange(8)
            return "bitflip", bytes(data)
        if roll == 2:
            data = bytearray(frame)
            data[1] = rng.choice((0, 255, rng.randrange(256)))      # stale CRC for that length
            return "bad-length", bytes(data)
        if roll == 3 and v2:
            # a re-framed payload of zero or huge length, with a CRC that matches it
            msg_id = frame[7] | frame[8] << 8 | frame[9] << 16
            payload = frame[10:-2]
            payload = rng.choice((b"", payload[:rng.randint(0, len(payload))],
                                  (payload + rng.randbytes(255))[:255]))
            return "reframed-length", _frame_v2(msg_id, payload, frame[4], frame[5], frame[6])
        if roll == 4 and v2:
            msg_id = frame[7] | frame[8] << 8 | frame[9] << 16
            return "bogus-signature", _frame_v2(msg_id, frame[10:-2], frame[4], frame[5], frame[6],
                                                incompat=1, signature=rng.randbytes(13))
        if roll == 5 and v2:
            data = bytearray(frame)
            data[2] = rng.randrange(2, 256)                          # unknown incompat flags
            return "bad-incompat", bytes(data)
        if roll == 6:
            return "trailing-garbage", frame + self._garbage()[:200]
        if roll == 7:
            return "leading-garbage", self._garbage()[:200] + frame
        return "duplicated", frame * rng.randint(2, 4)

    def _pick(self) -> tuple[str, bytes]:
        name = self.rng.choice(self._kinds)
        return name, self.rng.choice(self._by_kind[name])

    def _ground(self) -> tuple[str, bytes]:
        rng = self.rng
        roll = rng.random()
        if roll < 0.35:
            name, frame = self._pick()
            return f"absurd {name}", frame
        if roll < 0.6:
            return self._mutate(self._pick()[1])
        if roll < 0.75:
            return "random-valid-crc", self._random_valid_crc()
        if roll < 0.85:
            pieces = [self._pick()[1] if rng.random() < 0.6 else self._mutate(self._pick()[1])[1]
                      for _ in range(rng.randint(2, 8))]
            return "concatenated", b"".join(pieces)[:65507]
        return "garbage", self._garbage()

    def _sim_frame(self, t_us: int) -> bytes:
        rng = self.rng
        f = lambda: rng.choice((NAN, INF, -INF, 0.0, 1e30, rng.uniform(-1e3, 1e3)))  # noqa: E731
        i16 = lambda: rng.randint(-32768, 32767)                                     # noqa: E731
        state = HilStateQuaternion(t_us, (f(), f(), f(), f()), f(), f(), f(),
                                   rng.randint(-2**31, 2**31 - 1), rng.randint(-2**31, 2**31 - 1),
                                   rng.randint(-2**31, 2**31 - 1), i16(), i16(), i16(),
                                   rng.randint(0, 65535), rng.randint(0, 65535), i16(), i16(), i16())
        sensor = HilSensor(t_us, *(f() for _ in range(13)), rng.randint(0, 2**32 - 1),
                           rng.randint(0, 255))
        try:
            return self.sim_encoder.encode_sim_datagram(state, sensor)
        except OverflowError:      # 1e30 does not fit a float32: pymavlink would refuse it too
            return self.sim_encoder.encode_sim_datagram(state._replace(rollspeed=NAN),
                                                        sensor._replace(xacc=NAN, yacc=NAN,
                                                                        zacc=NAN, xgyro=NAN))

    def _times(self, hint_us: int | None) -> int:
        rng = self.rng
        if hint_us is not None and rng.random() < 0.6:   # on the step grid, near the current step
            return max(0, (hint_us // 1000 + rng.randint(-100, 100)) * 1000)
        return rng.choice((0, 1000, 2**64 - 1, rng.randrange(2**64), rng.randrange(10**9)))

    def _simlink(self, port: str, hint_us: int | None) -> tuple[str, bytes]:
        rng = self.rng
        roll = rng.random()
        if port == "ap-sim" and roll < 0.45:
            return "spoofed sim frame", self._sim_frame(self._times(hint_us))
        if port == "sim" and roll < 0.25:
            return "spoofed HEARTBEAT", self._pack(self.mav.heartbeat_encode(
                mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0, 0))
        if port == "sim" and roll < 0.5:
            controls = [rng.choice((NAN, INF, 1e9, -1e9, 1.0)) for _ in range(16)]
            return "spoofed HIL_ACTUATOR_CONTROLS", self.ap_encoder.encode_hil_actuator_controls(
                HilActuatorControls(self._times(hint_us), tuple(controls), 128, 1))
        if roll < 0.7:
            base = self._sim_frame(self._times(hint_us)) if port == "ap-sim" else \
                self.ap_encoder.encode_hil_actuator_controls(
                    HilActuatorControls(self._times(hint_us), (NAN,) * 16, 128, 1))
            return self._mutate(base)
        if roll < 0.8:
            return "random-valid-crc", self._random_valid_crc()
        return "garbage", self._garbage()

    def datagram(self, port: str, sim_time_hint_us: int | None = None) -> tuple[str, bytes]:
        """One fuzz datagram for ``port`` (see the module docstring) and what kind it is."""
        if port in ("gcs", "api"):
            while True:
                kind, data = self._ground()
                if kind.startswith("absurd") or self.is_inert(data):
                    break
                self.redrawn += 1
        elif port in ("ap-sim", "sim"):
            kind, data = self._simlink(port, sim_time_hint_us)
        else:
            raise ValueError(f"unknown port {port!r}")
        self.counts[port, kind] += 1
        return kind, data


def _check_corpus() -> None:
    """Every trusted corpus frame parses as one valid message (guards against a typo above)."""
    gen = FuzzGenerator(0)
    parser = mavlink.MAVLink(None)
    for name, frame in gen.ground_corpus:
        msgs = parser.parse_buffer(frame)
        assert msgs and len(msgs) == 1 and msgs[0].get_type() == name, (name, msgs)
        assert not (name != "COMMAND_LONG" and gen.effective(msgs[0])), (name, msgs[0])


if __name__ == "__main__":
    _check_corpus()
    print(f"{len(FuzzGenerator(0).ground_corpus)} corpus frames OK")
