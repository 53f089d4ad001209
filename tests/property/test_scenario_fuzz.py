"""Fuzzing the scenario parser (issue 14): mutated built-in scenarios give a `Scenario` or a
`ParameterError` whose message is one line and names the field, never another exception.

Each example mutates one built-in scenario's dict a few times: a value replaced by NaN, an
infinity, a huge or tiny number, a negative one, a value of the wrong type, a list of the wrong
length; an unknown key; a missing section. `make test` runs 300 examples, `make fuzz` 100,000
(`FUZZ_EXAMPLES=N make fuzz` sets another count).
"""

import math
import os
from typing import Any

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tiltrack.params import ParameterError, Scenario
from tiltrack.scenario import (
    SECTIONS,
    builtin_names,
    load_builtin,
    scenario_from_dict,
    scenario_to_dict,
)

EXAMPLES = int(os.environ.get("TILTRACK_FUZZ_EXAMPLES", "300"))
BASES = {name: scenario_to_dict(load_builtin(name)) for name in builtin_names()}

WEIRD = st.one_of(
    st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -1e308, 1e300, 1e-300, -1e-300,
                     0.0, -0.0, -1.0, 2**63, -(2**63), 10**30, True, False, "", "x", "inf",
                     "nan", [], [1.0], [1.0, 2.0], [1.0, 2.0, 3.0, 4.0], {}, {"a": 1}]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(2**70), max_value=2**70),
    st.text(max_size=8),
    st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=5),
)


@st.composite
def mutated(draw: Any) -> tuple[dict[str, Any], list[str]]:
    """A built-in scenario's dict after 1-4 mutations, and the names they touched."""
    data = {k: (dict(v) if isinstance(v, dict) else v)
            for k, v in BASES[draw(st.sampled_from(sorted(BASES)))].items()}
    touched: list[str] = []
    for _ in range(draw(st.integers(1, 4))):
        sections = sorted(k for k, v in data.items() if isinstance(v, dict))
        kind = draw(st.sampled_from(["value", "value", "value", "unknown key", "drop section",
                                     "unknown section"]))
        if kind == "unknown section" or not sections:
            name = draw(st.sampled_from(["colour", "cameras", "sim"]))
            data[name] = {"x": 1}
            touched.append(name)
            continue
        section = draw(st.sampled_from(sections))
        if kind == "drop section":
            del data[section]
            touched.append(section)
        elif kind == "unknown key":
            key = draw(st.sampled_from(["fxx", "durtion", "speed_", "gain"]))
            data[section][key] = 1.0
            touched.append(f"{section}.{key}")
        elif data[section]:
            key = draw(st.sampled_from(sorted(data[section])))
            data[section][key] = draw(WEIRD)
            touched.append(f"{section}.{key}")
    return data, touched


@settings(max_examples=EXAMPLES, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(mutated())
def test_a_mutated_scenario_is_a_scenario_or_a_one_line_error(case: tuple[dict[str, Any],
                                                                          list[str]]) -> None:
    data, _ = case
    try:
        result = scenario_from_dict(data)
    except ParameterError as exc:
        message = str(exc)
        assert message and "\n" not in message
        # It names a field: a section (and its key), a top-level name, or the unknown key.
        head = message.split(":", 1)[0]
        assert head.split(".")[0].split("[")[0] in {*SECTIONS, "scenario", "name",
                                                    "description"} or head in data, message
    else:
        assert isinstance(result, Scenario)
