import math

from sitl.tuning import FreeGain, coordinate_search


def test_search_finds_a_log_space_minimum_within_budget_and_bounds() -> None:
    calls = []

    def f(g: dict) -> float:
        calls.append(g)
        return (math.log(g["a"] / 3.0)) ** 2 + (math.log(g["b"] / 0.2)) ** 2

    r = coordinate_search(f, [FreeGain("a", 1.0, 0.1, 10.0), FreeGain("b", 1.0, 0.05, 5.0)], {}, 60, "x")
    assert r.evaluations == len(calls) <= 60
    assert abs(math.log(r.gains["a"] / 3.0)) < 0.1 and abs(math.log(r.gains["b"] / 0.2)) < 0.1
    assert all(0.1 <= c["a"] <= 10.0 and 0.05 <= c["b"] <= 5.0 for c in calls)


def test_search_is_deterministic_and_keeps_fixed_values() -> None:
    def f(g: dict) -> float:
        assert g["fixed"] == 7
        return abs(g["a"] - 2.0)

    free = [FreeGain("a", 1.0, 0.5, 4.0)]
    r1 = coordinate_search(f, free, {"fixed": 7}, 20, "x")
    r2 = coordinate_search(f, free, {"fixed": 7}, 20, "x")
    assert r1.gains == r2.gains and r1.history == r2.history and r1.gains["fixed"] == 7


def test_every_law_has_a_search_space_its_defaults_fill_and_its_law_accepts() -> None:
    """Each tuned law's free gains exist in its gains class, its current defaults lie in its box,
    and the comparators search what DDSMC searches (mfac) or DDSMC's observer range (baseline+I)."""
    from agent.control.factory import make_law
    from sitl.tuning import CORE_GAINS, SEARCH_SPACES, current_defaults

    for name, (free, fixed) in SEARCH_SPACES.items():
        defaults = current_defaults(name)
        assert set(defaults) == {g.name for g in free}
        for g in free:
            assert g.lo <= defaults[g.name] <= g.hi, (name, g.name)
        assert set(CORE_GAINS[name]) <= set(defaults)
        make_law("baseline" if name.startswith("baseline") else name, {**fixed, **defaults}, 1, 0.02)
    assert SEARCH_SPACES["mfac"] == SEARCH_SPACES["ddsmc"]
    h = {g.name: (g.lo, g.hi) for g in SEARCH_SPACES["ddsmc"][0]}["h_p"]
    assert {g.name: (g.lo, g.hi) for g in SEARCH_SPACES["baseline+I"][0]}["h_i"] == h
