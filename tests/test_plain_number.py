"""cell_config/numbers.py plain_number: the one writing of a number into YAML, JSON and URDF."""

from __future__ import annotations

import json
import math

import pytest
import yaml

from armcal.cell_config.numbers import parse_number, plain_number


@pytest.mark.parametrize("value,expected", [
    (2.0, 2), (-0.0, 0), (0.1, 0.1), (-3.5e-20, -3.5e-20), (1e300, 1e300),
    (float("inf"), "inf"), (float("-inf"), "-inf"), (float("nan"), "nan"),
])
def test_plain_number_is_the_plainest_exact_scalar(value, expected):
    out = plain_number(value)
    assert type(out) is type(expected) and out == expected


@pytest.mark.parametrize("value", [0.0, -0.0, 1.0, 0.1, 1 / 3, -2.5e-17, 123456789.125, 2.0**60, 1e300])
def test_plain_number_reads_back_as_the_same_double_everywhere(value):
    """YAML, JSON and the URDF reader (parse_number of its str) all give the double back."""
    out = plain_number(value)
    assert float(yaml.safe_load(yaml.safe_dump(out))) == value
    assert float(json.loads(json.dumps(out))) == value
    text = str(out)
    assert parse_number(text) == value
    if value == 0:
        assert text == "0"                 # no "-0" in a URDF


def test_non_finite_numbers_are_valid_json():
    json.loads(json.dumps([plain_number(math.inf), plain_number(math.nan)]), parse_constant=pytest.fail)
