"""ControllerKind: one enum for the three controllers that reads, compares, hashes and formats as its name."""
import json
import typing

import pytest

from offboard_ctrl.config import ControllerConfig, load_controller_config
from offboard_ctrl.controllers import ControllerKind as FromControllers
from offboard_ctrl.kinds import ControllerKind


def test_names_in_paper_order():
    assert ControllerKind.names() == ("SF", "SF-DOBC", "SF-iDOBC")
    assert all(type(n) is str for n in ControllerKind.names())
    assert FromControllers is ControllerKind


@pytest.mark.parametrize("kind", list(ControllerKind))
def test_formats_and_compares_as_its_name(kind):
    name = kind.value
    # the bytes written to CSV, JSON and logs are those of the plain string (on 3.11+ Enum.__format__ differs)
    assert f"{kind}" == str(kind) == "%s" % kind == format(kind, "") == name
    assert f"{kind:<10}|" == f"{name:<10}|"
    assert json.dumps({kind: kind}) == json.dumps({name: name})
    assert kind == name and name == kind and hash(kind) == hash(name)
    assert {name: 1}[kind] == 1 and kind in {name} and name in {kind}
    assert ControllerKind(name) is kind is ControllerKind.parse(name)


def test_capabilities():
    assert [k.has_observer for k in ControllerKind] == [False, True, True]
    assert [k.has_rbf for k in ControllerKind] == [False, False, True]


def test_unknown_name_is_one_clear_error():
    with pytest.raises(ValueError, match=r"unknown controller 'PID': choose from SF, SF-DOBC, SF-iDOBC"):
        ControllerKind.parse("PID")


def test_config_literal_comes_from_the_enum():
    assert typing.get_args(typing.get_type_hints(ControllerConfig)["controller"]) == ControllerKind.names()
    assert load_controller_config().controller in ControllerKind.names()
