"""Fuzz (hypothesis) of the bag reader and the reference loader: every mutated input is read or
refused with BagError / ReferenceFileError, with the traced memory of each bounded. A few
hundred examples here; bench/bench_fuzz.py runs thousands and reports the figures."""
from __future__ import annotations

import pytest

hypothesis = pytest.importorskip("hypothesis")
from fuzz_inputs import (
    MEMORY_BOUND_B,
    apply,
    bag_seeds,
    mutations,
    read_or_refuse_bag,
    read_or_refuse_reference,
    reference_seed,
    traced,
)
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

SETTINGS = settings(max_examples=150, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


@pytest.fixture(scope="module")
def seeds(tmp_path_factory):
    return bag_seeds(tmp_path_factory.mktemp("seeds"))


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    return tmp_path_factory.mktemp("fuzz")


def test_seeds_read(seeds, work):
    for name, data in seeds.items():
        p = work / f"{name}.mcap"
        p.write_bytes(data)
        assert read_or_refuse_bag(p) == "read", name
    p = work / "ref.npz"
    p.write_bytes(reference_seed())
    assert read_or_refuse_reference(p) == "read"


@SETTINGS
@given(data=st.data())
def test_fuzz_bag_reader(seeds, work, data):
    name = data.draw(st.sampled_from(sorted(seeds)))
    edits = data.draw(mutations(len(seeds[name])))
    p = work / "mutated.mcap"
    p.write_bytes(apply(seeds[name], edits))
    outcome, peak = traced(read_or_refuse_bag, p)
    assert outcome in ("read", "refused")
    assert peak < MEMORY_BOUND_B, (name, edits, peak)


@SETTINGS
@given(data=st.data())
def test_fuzz_reference_loader(work, data):
    seed = reference_seed()
    edits = data.draw(mutations(len(seed)))
    p = work / "mutated.npz"
    p.write_bytes(apply(seed, edits))
    outcome, peak = traced(read_or_refuse_reference, p)
    assert outcome in ("read", "refused")
    assert peak < MEMORY_BOUND_B, (edits, peak)
