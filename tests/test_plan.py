"""Fingerprints and plans (issue 5): what changes a fingerprint and what does not, the
reason each step runs, the diagrams. Pure Python: no torch, no simulator."""

from __future__ import annotations

from plaid_cli.curriculum import MemoryStore, dot, fingerprint, mermaid, plan

from curriculum_helpers import BASE, by_id, compile_text


def fps(tmp_path, text):
    return {p.step.id: p.fingerprint for p in plan(compile_text(tmp_path, text), MemoryStore())}


def test_description_does_not_change_fingerprints(tmp_path):
    a = fps(tmp_path, BASE)
    text = BASE.replace("  - id: flat\n", "  - id: flat\n    description: other words\n")
    text = text.replace("description: a small explicit curriculum", "description: changed")
    assert fps(tmp_path, text) == a


def test_settings_change_own_and_children_fingerprints(tmp_path):
    a = fps(tmp_path, BASE)
    b = fps(tmp_path, BASE.replace("learn: {task: flat}", "learn: {task: flat, settings: {lr: 0.001}}"))
    assert all(a[k] != b[k] for k in a)  # flat changed, and everything downstream of it
    c = fps(tmp_path, BASE.replace("tasks: [flat, steep]}", "tasks: [flat, steep], episodes: 3}"))
    assert c["eval"] != a["eval"] and all(c[k] == a[k] for k in a if k != "eval")


def test_parent_setting_changes_child_only_downstream(tmp_path):
    a = fps(tmp_path, BASE)
    b = fps(tmp_path, BASE.replace("budget: transfer", "budget: 999"))
    assert b["incline"] != a["incline"] and b["flat+incline"] != a["flat+incline"]
    assert b["flat"] == a["flat"] and b["flat-sighted"] == a["flat-sighted"]


def test_fingerprint_reads_input_file_contents(tmp_path):
    text = BASE.replace("inject: {from: flat,", "inject: {from: in.pt,")
    (tmp_path / "in.pt").write_bytes(b"one")
    steps = compile_text(tmp_path, text)
    s = by_id(steps)["flat-sighted"]
    a = fingerprint(s, {}, root=tmp_path)
    (tmp_path / "in.pt").write_bytes(b"two!")
    b = fingerprint(s, {}, root=tmp_path)
    assert a != b
    (tmp_path / "in.pt").unlink()
    planned = {p.step.id: p for p in plan(steps, MemoryStore(), root=tmp_path)}
    assert planned["flat-sighted"].status == "blocked"
    assert "in.pt" in planned["flat-sighted"].detail
    assert planned["incline"].status == "blocked"  # waits on it


def test_fingerprint_changes_with_format_version(tmp_path):
    s = compile_text(tmp_path, BASE)[0]
    assert fingerprint(s, {}, format_version=1) != fingerprint(s, {}, format_version=2)


def finished(p):
    return {"started": 1.0, "finished": 2.0, "fingerprint": p.fingerprint,
            "params_fingerprint": p.params_fingerprint,
            "parent_fingerprints": p.parent_fingerprints, "artifact": f"{p.step.id}.pt"}


def test_plan_reasons(tmp_path):
    steps = compile_text(tmp_path, BASE)
    first = plan(steps, MemoryStore())
    assert {p.reason for p in first} == {"missing"}
    store = MemoryStore({p.step.id: finished(p) for p in first})
    again = plan(steps, store)
    assert [(p.status, p.reason) for p in again] == [("skip", "cached")] * len(steps)

    # the incline budget changes: incline's settings changed, its children's parent changed
    changed = compile_text(tmp_path, BASE.replace("budget: transfer", "budget: 999"))
    r = {p.step.id: p.reason for p in plan(changed, store)}
    assert r == {"flat": "cached", "flat-sighted": "cached", "incline": "settings changed",
                 "flat+incline": "parent changed", "eval": "parent changed"}

    # started but not finished -> incomplete; a never-recorded parent reruns its children
    store.records["incline"] = {"started": 1.0, "fingerprint": again[2].fingerprint}
    del store.records["flat"]
    r = {p.step.id: p.reason for p in plan(steps, store)}
    assert r["flat"] == "missing" and r["flat-sighted"] == "parent changed"
    assert r["incline"] == "incomplete"
    assert r["flat+incline"] == "parent changed"


def test_mermaid_and_dot_contain_every_step(tmp_path):
    planned = plan(compile_text(tmp_path, BASE), MemoryStore())
    m = mermaid(planned)
    assert m.startswith("flowchart TD")
    for p in planned:
        assert p.step.id in m
    assert m.count("-->") == 6  # flat->sighted->incline, sighted/incline->distill, 2 -> eval
    d = dot(planned)
    assert d.startswith("digraph") and all(f'"{p.step.id}"' in d for p in planned)
    assert '"flat-sighted" -> "incline";' in d


def test_fingerprints_stay_what_finished_runs_recorded(tmp_path):
    # Finished runs are cached by these values: a refactoring must not change them (bump
    # FINGERPRINT_VERSION where a param's meaning really changes, and update them here).
    assert fps(tmp_path, BASE) == {
        "flat": "db7ff3ef66caee5c8dc341fd17ddff16dc79e3e21724e9a874bb291d9d11508a",
        "flat-sighted": "e36d8cdb2ff757b0a7e05aeec8377dc532c62cc7ba4b342affd10af0ea84e48b",
        "incline": "8a02331ccf28d166bed722a8954ddb12eba831a1117ef83d1360cc4af2e239f4",
        "flat+incline": "c944f85635208444712e0aff26ebc5a1b3a00bc38460028101d1651814a6674e",
        "eval": "0a2c7ec78257c61b6e0481a6916b2b81cec50347eaef28366c5ffb37330a3495",
    }
