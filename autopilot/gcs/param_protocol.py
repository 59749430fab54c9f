"""The parameter protocol of :class:`autopilot.gcs.client.GcsClient` (a mixin: it uses the
client's link, waits and retries): PARAM_REQUEST_LIST collected by index with the missing
indices re-requested, PARAM_REQUEST_READ, PARAM_SET encoded for the param's type as the vehicle
reports it (INT32 bytewise, as PX4) and verified by its PARAM_VALUE echo, and QGroundControl
``.params`` save/load."""

from __future__ import annotations

from collections.abc import Callable

from autopilot.gcs.types import GcsTimeout, LoadReport, Param, ParamRejected, values_equal
from params.mavlink_codec import ParamSetExact, pack_param_value, unpack_param_value
from params.qgc_file import format_qgc_entries, parse_qgc_entries
from params.schema import ParamError
from simlink.contract.atomic_io import write_atomic

PARAM_STALL_S = 0.3                  # a list download with no new index for this long: re-request


class ParamProtocol:
    """Params of the vehicle a :class:`~autopilot.gcs.client.GcsClient` talks to."""

    def param_list(self) -> list[Param]:
        """Every param, by index (PARAM_REQUEST_LIST, then missing indices by index)."""
        ts, tc = self.target_system, self.target_component
        got: dict[int, Param] = {}
        count: int | None = None
        self._send(self.conn.mav.param_request_list_encode(ts, tc))
        attempt = 0
        progressed = False
        while True:
            window = self.timeout_s if count is None else min(self.timeout_s, PARAM_STALL_S)
            msg = self._wait(lambda m: self._is(m, "PARAM_VALUE"), window)
            if msg is not None:
                if count is None or msg.param_count != count:
                    count = msg.param_count
                    got = {i: p for i, p in got.items() if i < count}
                if 0 <= msg.param_index < count and msg.param_index not in got:
                    got[msg.param_index] = self._param_from(msg)
                    progressed = True
                if len(got) >= count:
                    return [got[i] for i in range(count)]
                continue
            if progressed:
                attempt, progressed = 0, False
            if attempt >= self.retries:
                have = "nothing" if count is None else f"{len(got)} of {count}"
                raise self._timeout(f"param list incomplete after {self.attempts} attempts: "
                                 f"received {have}")
            attempt += 1
            if count is None:
                self._send(self.conn.mav.param_request_list_encode(ts, tc))
            else:
                for index in (i for i in range(count) if i not in got):
                    self._send(self.conn.mav.param_request_read_encode(ts, tc, b"", index))

    @staticmethod
    def _check_name(name: str) -> bytes:
        try:
            raw = name.encode("ascii")
        except UnicodeEncodeError:
            raise ValueError(f"param name {name!r} is not ASCII") from None
        if not 0 < len(raw) <= 16:
            raise ValueError(f"param name {name!r} must be 1 to 16 characters")
        return raw

    def _param_answer(self, name: str):
        return lambda m: (self._from_vehicle(m) and m.get_type() in ("PARAM_VALUE", "PARAM_ERROR")
                          and m.param_id == name)

    def param_get(self, name: str) -> Param:
        raw = self._check_name(name)
        ts, tc = self.target_system, self.target_component
        for _ in range(self.attempts):
            self._send(self.conn.mav.param_request_read_encode(ts, tc, raw, -1))
            msg = self._wait(self._param_answer(name), self.timeout_s)
            if msg is None:
                continue
            if msg.get_type() == "PARAM_ERROR":
                raise ParamRejected(msg.error, None, name)
            return self._param_from(msg)
        raise self._timeout(f"no answer for param {name} after {self.attempts} attempts")

    def param_set(self, name: str, value) -> Param:
        """Set ``name`` (its type read from the vehicle first); returns the echoed param."""
        return self._set(self.param_get(name), value)

    def _set(self, current: Param, value) -> Param:
        name = current.name
        try:
            raw_value = pack_param_value(value, current.param_type, name)
        except ParamError as exc:          # the codec's type/range errors: the caller's input
            raise ValueError(str(exc)) from None
        requested = unpack_param_value(raw_value, current.param_type)
        ts, tc = self.target_system, self.target_component
        other = None
        for _ in range(self.attempts):
            self._send(ParamSetExact(raw_value, ts, tc, name.encode("ascii"), current.param_type))
            deadline = self._clock() + self.timeout_s
            while True:
                msg = self._wait(self._param_answer(name), max(0.0, deadline - self._clock()))
                if msg is None:
                    break
                if msg.get_type() == "PARAM_ERROR":
                    # the vehicle follows its PARAM_ERROR with the value in effect
                    echo = self._wait(lambda m: self._is(m, "PARAM_VALUE") and m.param_id == name,
                                      min(self.timeout_s, 0.5))
                    in_effect = self._param_from(echo).value if echo is not None else None
                    raise ParamRejected(msg.error, in_effect, name, requested, current.param_type)
                echoed = self._param_from(msg)
                if values_equal(echoed.value, requested):
                    return echoed
                other = echoed.value       # an older value still in flight: keep waiting
        if other is not None:
            raise ParamRejected(None, other, name, requested, current.param_type)
        raise self._timeout(f"no PARAM_VALUE echo for {name} after {self.attempts} attempts")

    def param_set_many(self, writes: list[tuple[Param, float]]) -> dict[str, Param]:
        """Several PARAM_SETs sent together (each param's type as in ``writes``' Param, read
        from the vehicle before), each verified by its PARAM_VALUE echo: one round trip
        instead of one per param. The rules of :meth:`param_set`: a PARAM_ERROR raises
        :class:`ParamRejected`, an echo of another value after every attempt too, no echo
        :class:`GcsTimeout`. Returns the echoed params by name."""
        wanted = {}
        for current, value in writes:
            try:
                raw = pack_param_value(value, current.param_type, current.name)
            except ParamError as exc:
                raise ValueError(str(exc)) from None
            wanted[current.name] = (current, raw, unpack_param_value(raw, current.param_type))
        done: dict[str, Param] = {}
        other: dict[str, float] = {}
        ts, tc = self.target_system, self.target_component

        def answer(m) -> bool:
            return (self._from_vehicle(m) and m.get_type() in ("PARAM_VALUE", "PARAM_ERROR")
                    and m.param_id in wanted and m.param_id not in done)

        for _ in range(self.attempts):
            for name, (current, raw, _) in wanted.items():
                if name not in done:
                    self._send(ParamSetExact(raw, ts, tc, name.encode("ascii"), current.param_type))
            deadline = self._clock() + self.timeout_s
            while len(done) < len(wanted):
                msg = self._wait(answer, max(0.0, deadline - self._clock()))
                if msg is None:
                    break
                name = msg.param_id
                current, _, requested = wanted[name]
                if msg.get_type() == "PARAM_ERROR":
                    raise ParamRejected(msg.error, None, name, requested, current.param_type)
                echoed = self._param_from(msg)
                if values_equal(echoed.value, requested):
                    done[name] = echoed
                else:
                    other[name] = echoed.value       # an older value still in flight
            if len(done) == len(wanted):
                return done
        missing = [n for n in wanted if n not in done]
        for name in missing:
            if name in other:
                current, _, requested = wanted[name]
                raise ParamRejected(None, other[name], name, requested, current.param_type)
        raise self._timeout(f"no PARAM_VALUE echo for {', '.join(missing)} after "
                            f"{self.attempts} attempts")

    def param_save(self, path) -> list[Param]:
        """Every param, written atomically as a QGroundControl ``.params`` file."""
        params = self.param_list()
        text = format_qgc_entries(((p.name, p.value, p.param_type) for p in params),
                                  self.target_system, self.target_component)
        write_atomic(path, text)
        return params

    def param_load(self, path, on_change: Callable[[str, str, str], None] | None = None) -> LoadReport:
        """Set every param of a ``.params`` file that differs from the vehicle's value.

        A badly formed file raises :class:`~params.qgc_file.ParamFileError` (a
        ValueError) before anything is sent. Each param the vehicle refuses (or does not
        have, or that times out) is listed in ``LoadReport.failed``; the rest still load.
        """
        entries = parse_qgc_entries(path)
        on_vehicle = {p.name: p for p in self.param_list()}
        report = LoadReport()
        for entry in entries:
            current = on_vehicle.get(entry.name)
            if current is None:
                report.failed.append((entry.name, "no such parameter on the vehicle (DOES_NOT_EXIST)"))
                continue
            if current.param_type != entry.param_type:
                report.failed.append((entry.name, f"file has type {entry.param_type}, the vehicle "
                                                  f"{current.param_type} (TYPE_MISMATCH)"))
                continue
            try:
                wanted = unpack_param_value(pack_param_value(entry.value, current.param_type,
                                                             entry.name), current.param_type)
            except ParamError as exc:
                report.failed.append((entry.name, str(exc)))
                continue
            if values_equal(current.value, wanted):
                report.unchanged.append(entry.name)
                continue
            try:
                echoed = self._set(current, entry.value)
            except (ParamRejected, GcsTimeout) as exc:
                report.failed.append((entry.name, str(exc)))
                continue
            change = (entry.name, current.text, echoed.text)
            report.changed.append(change)
            if on_change is not None:
                on_change(*change)
        return report

