"""The firmware node stores the PARAM_SETs of one pass with one write, then answers each.

The node runs in this process on a real state folder; frames come and go through an
in-memory transport (bytes in, bytes out, as zenoh's payloads), and the store counts
its writes (each still a real atomic write to disk).
"""

from __future__ import annotations

from pathlib import Path

from memory_transport import MemoryTransport

from firmware_sim.node import Node
from firmware_sim.storage import StateDir
from shared import wire
from shared.wire import mavlink


class _CountingStore(StateDir):
    def __init__(self, root: Path) -> None:
        super().__init__(root)
        self.writes = 0

    def save_params(self, values: dict[str, float]) -> None:
        self.writes += 1
        super().save_params(values)


def _node(tmp_path: Path) -> tuple[Node, MemoryTransport, _CountingStore, object]:
    store = _CountingStore(tmp_path / "state")
    node = Node(1, store)
    pipe = MemoryTransport()
    node.add_transport(pipe)
    return node, pipe, store, wire.new_mav(wire.GCS_SYSID, wire.GCS_COMPID)


def _answers(pipe: MemoryTransport) -> list[tuple]:
    """("PARAM_VALUE", name, value) and ("STATUSTEXT", whole text), in the order sent."""
    reader = wire.FrameReader(wire.new_mav(wire.GCS_SYSID, wire.GCS_COMPID))
    joiner = wire.StatusTextJoiner()
    out = []
    for msg in (m for data in pipe.sent for _, m in reader.feed(data)):
        if msg.get_type() == "PARAM_VALUE":
            out.append(("PARAM_VALUE", wire.text_field(msg.param_id), msg.param_value))
        elif msg.get_type() == "STATUSTEXT" and (text := joiner.add(1, msg)) is not None:
            out.append(("STATUSTEXT", text))
    return out


def _sets(gcs, values: dict[str, float]) -> bytes:
    return b"".join(gcs.param_set_encode(1, 1, n.encode(), v, mavlink.MAV_PARAM_TYPE_REAL32)
                    .pack(gcs) for n, v in values.items())


def test_a_batch_of_sets_is_one_store_write_then_every_answer(tmp_path) -> None:
    node, pipe, store, gcs = _node(tmp_path)
    values = {"FOPID_KP": 120.0, "FOPID_KI": 60.0, "FOPID_KD": 33.0, "FOPID_MU": 0.25}
    pipe._deliver(_sets(gcs, values), None)  # one payload, as param_set_many sends it
    node.service()
    node.flush()
    assert store.writes == 1
    got = {a[1]: a[2] for a in _answers(pipe) if a[0] == "PARAM_VALUE"}
    assert got == values
    assert StateDir(tmp_path / "state").load_params()["FOPID_KI"] == 60.0  # on disk


def test_a_refused_set_in_a_batch_keeps_the_order_and_the_others(tmp_path) -> None:
    node, pipe, store, gcs = _node(tmp_path)
    pipe._deliver(_sets(gcs, {"FOPID_KP": 99.0, "FOPID_LAM": 5.0, "FOPID_KD": 12.0}), None)
    node.service()
    node.flush()
    got = _answers(pipe)
    # KP stored and answered before LAM's refusal; KD after it
    assert [a[:2] for a in got] == [
        ("PARAM_VALUE", "FOPID_KP"), ("STATUSTEXT", got[1][1]), ("PARAM_VALUE", "FOPID_LAM"),
        ("PARAM_VALUE", "FOPID_KD")]
    assert got[1][1].startswith("PARAM_SET FOPID_LAM rejected")
    assert store.writes == 2  # KP before the refusal, KD after it
    assert node.params["FOPID_LAM"] != 5.0 and node.params["FOPID_KD"] == 12.0


def test_a_failed_write_rejects_the_whole_batch(tmp_path) -> None:
    node, pipe, store, gcs = _node(tmp_path)
    before = node.params["FOPID_KP"]
    store.save_params(node.params.as_dict())  # a store file, then a folder in the way of
    (tmp_path / "state" / "params.json.prev" / "x").mkdir(parents=True)  # its previous
    store.writes = 0  # generation: the rename fails (even as root)
    pipe._deliver(_sets(gcs, {"FOPID_KP": 120.0, "FOPID_KI": 60.0}), None)
    node.service()
    node.flush()
    got = _answers(pipe)
    texts = [a[1] for a in got if a[0] == "STATUSTEXT"]
    assert len(texts) == 2 and all("store write failed" in t for t in texts)
    values = {a[1]: a[2] for a in got if a[0] == "PARAM_VALUE"}
    assert values["FOPID_KP"] == before and node.params["FOPID_KP"] == before
