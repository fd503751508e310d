"""The one `KEY=VALUE` override parser (core/profiles.py) of `cugro train --set`, `agent-benchmark --set`,
`pump-turbine calibrate --set` / `train --hp` and the learner node's `config_overrides`."""

from __future__ import annotations

import pytest

from cugro_ros.core.profiles import ConfigError, parse_override, parse_overrides


@pytest.mark.parametrize(("text", "expected"), [
    ("critic.steps=200", ("critic.steps", 200)),
    ("critic.lr=1e-3", ("critic.lr", 1e-3)),                  # YAML 1.1 reads "1e-3" as a string
    ("lr=2.5E4", ("lr", 2.5e4)),
    ("behavior.net.widths=[8, 4]", ("behavior.net.widths", [8, 4])),
    ("topics=[a, b]", ("topics", ["a", "b"])),
    ("behavior.epochs=null", ("behavior.epochs", None)),
    ("behavior.epochs=", ("behavior.epochs", None)),          # an empty value is YAML's null
    ("one_pass.enabled=true", ("one_pass.enabled", True)),
    ("one_pass.enabled=false", ("one_pass.enabled", False)),
    ("gac.exploration=ou", ("gac.exploration", "ou")),
    ("name=inf", ("name", "inf")),                            # a word stays a word (YAML's .inf is the number)
    ("expr=a=b=c", ("expr", "a=b=c")),                        # split at the first '='
    ("map={a: 1, b: [2]}", ("map", {"a": 1, "b": [2]})),
    ("  critic.steps  = 5", ("critic.steps", 5)),             # the key stripped
    ("label='007'", ("label", "007")),                        # quoted: a string
])
def test_a_value_is_read_as_yaml(text, expected):
    assert parse_override(text) == expected


@pytest.mark.parametrize(("text", "error"), [
    ("critic.steps", r"^--set 'critic.steps': expected KEY=VALUE$"),
    ("=5", r"^--set '=5': the key before '=' is empty$"),
    ("  =5", r"the key before '=' is empty"),
    ("x=[1, 2", r"^--set 'x=\[1, 2': the value is not valid YAML"),
])
def test_a_malformed_override_is_one_error_naming_it(text, error):
    with pytest.raises(ConfigError, match=error):
        parse_override(text, "--set")


def test_a_later_override_of_a_key_replaces_an_earlier_one():
    assert parse_overrides(["a=1", "b=[1, 2]", "a=3"], "--set") == {"a": 3, "b": [1, 2]}
    assert parse_overrides([]) == {}
