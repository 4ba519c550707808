"""pipeline/experiments/spec.py: the compared methods come from the sampler registry, in its order."""

from pipeline.experiments.spec import ALL_METHODS, REFERENCE_METHOD, SEQUENCE_METHODS
from pipeline.samplers import methods


def test_method_lists_keep_the_order_metrics_csv_rows_are_in():
    # The row order of every metrics.csv: changing it changes every result folder.
    assert ALL_METHODS == ("tmms", "median_cut", "structured", "q2tree", "hsw", "lightcuts", "fhis", "mcis")
    assert SEQUENCE_METHODS == ("tmms", "tmms_temporal", *ALL_METHODS[1:])


def test_every_registered_sampler_but_the_reference_is_compared():
    registry = methods()
    assert set(SEQUENCE_METHODS) == set(registry) - {REFERENCE_METHOD}
    assert set(ALL_METHODS) == {m for m in SEQUENCE_METHODS if not registry[m].temporal}
