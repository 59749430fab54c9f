"""Garbage in, nothing out of place (docs/protocol.md): a flying vehicle fuzzed on every port.

Random bytes, truncated / concatenated / bit-flipped MAVLink, valid-CRC frames with absurd
contents for every message the vehicle handles, spoofed sim frames and floods go to the GCS and
API links, the autopilot's sim-link socket and the simulator's port while the vehicle holds at
2.5 m. Bounded for CI (a few thousand datagrams, seconds); ``tools/fuzz_links.py`` soaks with
hundreds of thousands. What "nothing out of place" means is checked in
:func:`fuzz_campaign.run_campaign`.
"""

from __future__ import annotations

from autopilot.testing.fuzz import PORTS, FuzzGenerator
from autopilot.testing.fuzz_campaign import run_campaign
from params.schema import ParamSchema


def test_corpus_is_absurd_but_well_formed():
    """Every corpus frame is one valid message; none but the COMMAND_LONGs (checked one by one
    in the corpus' comments) would act by the conservative classifier."""
    from autopilot.testing.fuzz import _check_corpus
    _check_corpus()
    gen = FuzzGenerator(7)
    for i in range(2000):
        kind, data = gen.datagram(PORTS[i % 4], 5_000_000)
        if PORTS[i % 4] in ("gcs", "api") and not kind.startswith("absurd"):
            assert gen.is_inert(data), kind
    # seeded: the same seed gives the same datagrams
    a, b = FuzzGenerator(3), FuzzGenerator(3)
    assert [a.datagram("gcs") for _ in range(200)] == [b.datagram("gcs") for _ in range(200)]


def test_fuzzed_vehicle_keeps_flying_and_counts_drops(procs, tmp_path):
    report = run_campaign(procs, tmp_path / "fuzz", datagrams=6000, seed=1, rate_hz=3000.0)
    print("\n" + report.table())
    assert not report.problems, report.table()
    assert report.params_identical and report.params_checked == len(ParamSchema.load())
    assert abs(report.altitude_m - 2.5) <= 0.3
    assert report.sim_time_after_s > report.sim_time_before_s
    # every port was hit, the drops were counted on each
    assert all(report.by_port[port] == 1500 for port in PORTS)
    links = report.autopilot_counters["links"]
    assert links["gcs"]["bad_datagrams"] > 0 and links["api"]["bad_datagrams"] > 0
    assert report.autopilot_counters["sim_link"]["foreign_source"] > 0
    assert report.sim_foreign_datagrams > 0
    assert report.errors_comm > 0 and report.drop_rate_comm > 0
    assert report.drop_statustext.startswith("Drops: gcs ")
