"""pipeline/experiments/spec.py and paper.py: the method lists come from the sampler registry's flags."""

from pipeline.experiments.paper import (
    PAPER_TABLE3,
    PAPER_TABLE4_AVERAGE_RANK,
    PAPER_TABLE5_S,
    paper_methods,
    sweep_methods,
)
from pipeline.experiments.spec import RunSettings, compared_methods
from pipeline.samplers import methods


def test_method_lists_keep_the_order_metrics_csv_rows_are_in():
    # The row order of every metrics.csv and the column order of the paper's tables: changing one
    # changes every result folder.
    compared = compared_methods()
    assert compared == (
        "tmms",
        "tmms_paper",
        "median_cut",
        "structured",
        "q2tree",
        "hsw",
        "lightcuts",
        "fhis",
        "mcis",
    )
    assert compared_methods(temporal=True) == ("tmms", "tmms_paper", "tmms_temporal", *compared[2:])
    assert paper_methods() == ("structured", "hsw", "q2tree", "lightcuts", "fhis", "tmms")
    assert sweep_methods() == (*paper_methods(), "tmms_paper", "median_cut", "mcis")
    assert RunSettings().methods == list(compared)


def test_every_registered_sampler_but_the_reference_is_compared():
    registry = methods()
    references = {m for m, info in registry.items() if info.is_reference}
    assert references == {"ground_truth"}
    assert set(compared_methods(temporal=True)) == set(registry) - references
    assert set(compared_methods()) == {m for m in compared_methods(temporal=True) if not registry[m].temporal}
    assert set(sweep_methods()) == set(compared_methods())


def test_the_paper_methods_are_those_of_the_papers_own_tables():
    assert set(paper_methods()) == set(PAPER_TABLE5_S) == set(PAPER_TABLE4_AVERAGE_RANK)
    assert all(set(ranks) == set(paper_methods()) for ranks in PAPER_TABLE3.values())
