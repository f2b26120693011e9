"""The controller registry (rt/contract/registry.py) against the DBC: the nodes it lists are the nodes that
send a lockstep acknowledge, each builds an adapter that sends its node's command messages, and the
`beips ctrl` kind/drive of each finds it again."""
from __future__ import annotations

import pytest

from rt.frames import database
from rt.contract import registry

DB = database.default_database()


def _dbc_controllers() -> set[str]:
    """Independent of rt.timing.lockstep: the senders of the *_Ack messages of the DBC."""
    return {s for m in DB.messages if m.name.endswith("_Ack") for s in m.senders}


def test_the_registry_lists_the_dbc_controller_nodes():
    assert {s.node for s in registry.builtin()} == _dbc_controllers()
    assert len(registry.CONTROLLERS) == len(registry.BY_NODE)          # no node twice


@pytest.mark.parametrize("spec", registry.CONTROLLERS, ids=lambda s: s.node)
def test_each_spec_builds_the_adapter_of_its_node(spec):
    a = spec.make_adapter()
    assert a.node == spec.node
    sent = {m.name for m in database.messages_sent_by(spec.node, DB) if not m.name.endswith(("_Ack", "_Hello"))}
    assert set(a.commands) == sent and sent
    assert registry.lookup(spec.kind, spec.drive or 1) is spec
    assert registry.by_node(spec.node) is spec


def test_a_controller_of_ones_own_goes_behind_the_adapter():
    mine = object()
    assert registry.by_node("DRV2_CTRL").make_adapter(controller=mine).controller is mine


def test_unknown_kind_drive_and_node_are_one_line_errors():
    with pytest.raises(ValueError, match="unknown controller kind 'pump'; use one of converter, charger, drive"):
        registry.lookup("pump")
    with pytest.raises(ValueError, match="--drive must be 1 or 2, got 3"):
        registry.lookup("drive", 3)
    with pytest.raises(ValueError, match="unknown node 'DRV3_CTRL'; controller nodes: CHG_CTRL, CONV_CTRL"):
        registry.by_node("DRV3_CTRL")


def test_a_table_that_disagrees_with_the_dbc_is_refused(monkeypatch):
    monkeypatch.setattr(registry, "BY_NODE", {k: v for k, v in registry.BY_NODE.items() if k != "CHG_CTRL"})
    with pytest.raises(RuntimeError, match="DBC's controller nodes"):
        registry.builtin.__wrapped__()
