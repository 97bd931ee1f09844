"""Options: a robust weight function and its parameter are one setting, given in any order.

Regression tests of a bug that lost configuration silently: setting ``weight`` reset
``weight_param`` to the function's default, and config keys were applied in file order, so a
file with ``weight_param = 0.05`` above ``weight = "huber"`` ran with Huber k = 1.345 (the same
for keyword arguments and for ``depth_weight`` / ``depth_weight_param``). A parameter that cannot
apply (one given with ``l2``, which has none; a value out of range) is a ``ValueError`` naming
the option.

The names are imported from the places they have had since before the options moved to
:mod:`densevo.options`, so that these tests run on the code before the fix too.
"""

from __future__ import annotations

import itertools
import json
import math

import pytest

import densevo
from densevo.cli.config import build_options, read_config
from densevo.odometry import OdometryOptions, align_options_from_dict, align_options_to_dict

#: (function option, parameter option)
WEIGHTS = [("weight", "weight_param"), ("depth_weight", "depth_weight_param")]


def close(a: float, b: float) -> bool:
    return math.isclose(a, b, rel_tol=1e-6)  # parameters are stored as float32


# ------------------------------------------------------------------------------------------------
# order-free


@pytest.mark.parametrize("weight,param", WEIGHTS)
def test_keyword_order_does_not_matter(weight, param):
    before = densevo.AlignOptions(**{param: 0.05, weight: "huber"})
    after = densevo.AlignOptions(**{weight: "huber", param: 0.05})
    for o in (before, after):
        assert getattr(o, weight) == "huber"
        assert close(getattr(o, param), 0.05), (weight, getattr(o, param))


@pytest.mark.parametrize("weight,param", WEIGHTS)
def test_attribute_order_does_not_matter(weight, param):
    o = densevo.AlignOptions()
    setattr(o, param, 0.05)
    setattr(o, weight, "cauchy")
    assert getattr(o, weight) == "cauchy" and close(getattr(o, param), 0.05)
    p = densevo.AlignOptions()
    setattr(p, weight, "cauchy")
    setattr(p, param, 0.05)
    assert align_options_to_dict(o) == align_options_to_dict(p)


def test_weight_alone_gets_its_default_parameter():
    # The conventional constants (robust.hpp): not set means the function's own default.
    for name, default in [("huber", 1.345), ("cauchy", 2.3849), ("tukey", 4.6851),
                          ("student_t", 5.0), ("laplace", 0.01), ("l2", 0.0)]:
        o = densevo.AlignOptions(weight=name, depth_weight=name)
        assert close(o.weight_param, default) and close(o.depth_weight_param, default), name
        p = densevo.AlignOptions()
        p.weight = name
        assert close(p.weight_param, default), name


@pytest.mark.parametrize("weight,param", WEIGHTS)
def test_mapping_order_does_not_matter(weight, param):
    for items in itertools.permutations([(param, 0.05), (weight, "huber"), ("levels", 3)]):
        o = align_options_from_dict(dict(items))
        assert getattr(o, weight) == "huber" and close(getattr(o, param), 0.05), items
        assert o.levels == 3


TOML_PARAM_FIRST = """\
[align]
weight_param = 0.05
weight = "huber"
depth_weight_param = 0.2
depth_weight = "cauchy"
geometric_weight = 0.5
"""

TOML_WEIGHT_FIRST = """\
[align]
weight = "huber"
weight_param = 0.05
depth_weight = "cauchy"
depth_weight_param = 0.2
geometric_weight = 0.5
"""


@pytest.mark.parametrize("text", [TOML_PARAM_FIRST, TOML_WEIGHT_FIRST],
                         ids=["param_first", "weight_first"])
def test_config_file_order_does_not_matter(tmp_path, text):
    pytest.importorskip("tomllib", reason="reading TOML needs Python 3.11 (tomllib)")
    path = tmp_path / "opts.toml"
    path.write_text(text)
    options = build_options(read_config(path), source=f"config {path}")
    a = options.align
    assert (a.weight, a.depth_weight) == ("huber", "cauchy")
    assert close(a.weight_param, 0.05), a.weight_param
    assert close(a.depth_weight_param, 0.2), a.depth_weight_param


def test_json_config_and_flat_keys_order_does_not_matter(tmp_path):
    path = tmp_path / "opts.json"
    path.write_text(json.dumps({"weight_param": 0.05, "mode": "keyframe", "weight": "tukey"}))
    options = build_options(read_config(path))
    assert options.mode == "keyframe"
    assert options.align.weight == "tukey" and close(options.align.weight_param, 0.05)
    nested = OdometryOptions.from_dict({"align": {"depth_weight_param": 3.0,
                                                  "depth_weight": "student_t"}})
    assert nested.align.depth_weight == "student_t"
    assert close(nested.align.depth_weight_param, 3.0)


def test_round_trip_keeps_every_weight():
    for name in ("l2", "huber", "laplace", "cauchy", "tukey", "student_t"):
        o = densevo.AlignOptions(weight=name, depth_weight=name)
        if name != "l2":
            o.weight_param = 0.7
            o.depth_weight_param = 0.3
        d = align_options_to_dict(o)
        assert align_options_to_dict(align_options_from_dict(d)) == d
        assert align_options_to_dict(densevo.AlignOptions(**d)) == d
        assert align_options_to_dict(OdometryOptions(align=o).copy().align) == d


# ------------------------------------------------------------------------------------------------
# parameters that cannot apply


@pytest.mark.parametrize("weight,param", WEIGHTS)
def test_parameter_given_with_l2_is_rejected(weight, param):
    for kwargs in ({weight: "l2", param: 0.05}, {param: 0.05, weight: "l2"}):
        with pytest.raises(ValueError, match=param):
            densevo.AlignOptions(**kwargs)
        with pytest.raises(ValueError, match=param):
            align_options_from_dict(kwargs)
    o = densevo.AlignOptions(**{weight: "l2"})
    with pytest.raises(ValueError, match=param):
        setattr(o, param, 0.05)
    assert getattr(o, param) == 0.0  # unchanged by the rejected value
    setattr(o, param, 0.0)  # l2's only value: accepted (a round trip writes it)


@pytest.mark.parametrize("weight,param", WEIGHTS)
def test_switching_to_l2_with_a_parameter_set_is_rejected(weight, param):
    o = densevo.AlignOptions(**{weight: "huber", param: 2.0})
    with pytest.raises(ValueError, match=param):
        setattr(o, weight, "l2")
    assert getattr(o, weight) == "huber" and close(getattr(o, param), 2.0)
    # The way out that the message names: the parameter back to the function's default.
    setattr(o, param, 1.345)
    setattr(o, weight, "l2")
    assert getattr(o, weight) == "l2" and getattr(o, param) == 0.0


@pytest.mark.parametrize("weight,param", WEIGHTS)
@pytest.mark.parametrize("value", [0.0, -1.0, float("nan"), float("inf")])
def test_parameter_out_of_range_is_rejected(weight, param, value):
    for name in ("huber", "laplace", "cauchy", "tukey", "student_t"):
        with pytest.raises(ValueError, match=param):
            densevo.AlignOptions(**{param: value, weight: name})
        o = densevo.AlignOptions(**{weight: name})
        with pytest.raises(ValueError, match=param):
            setattr(o, param, value)


def test_config_file_with_a_parameter_that_cannot_apply_names_it(tmp_path):
    path = tmp_path / "opts.json"
    path.write_text(json.dumps({"align": {"weight_param": 0.05, "weight": "l2"}}))
    with pytest.raises(ValueError, match="weight_param") as info:
        build_options(read_config(path), source=f"config {path}")
    assert str(path) in str(info.value)
    path.write_text(json.dumps({"align": {"depth_weight": "tukey", "depth_weight_param": -2}}))
    with pytest.raises(ValueError, match="depth_weight_param"):
        build_options(read_config(path))
