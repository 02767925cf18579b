"""A local hub that cannot be broken from outside: names that leave the hub are refused, an
interrupted publish leaves the previous revision current, concurrent publishes keep the hub
consistent, and a pull is checked against its revision's checksums."""

import json
import multiprocessing
import os
import shutil

import pytest

from marmot_hub.errors import CorruptFile, MarmotError
from marmot_hub.hub import LocalHub, pull
from marmot_hub.hub.checksums import MANIFEST, write_manifest
from marmot_hub.hub.local import folder_digest
from marmot_hub.verify import verify


def staged(tmp_path, text: str):
    """A small model-like folder with its checksums, as publish stages it."""
    folder = tmp_path / f"stage-{text}"
    (folder / "sub").mkdir(parents=True, exist_ok=True)
    (folder / "notes.json").write_text(json.dumps({"note": text}))
    (folder / "sub" / "weights.bin").write_bytes(text.encode() * 100)
    write_manifest(folder)
    return folder


def consistent(hub: LocalHub, repo_id: str) -> list[str]:
    """Revisions of a repository after checking the hub's invariants: the ref names a revision in the
    history, the history names revisions that are there, and every visible revision folder is whole
    (its files hash to its name; one a publish died before naming is whole but not in the history)."""
    repo = hub.repo(repo_id, "model")
    history = [e["revision"] for e in hub.history(repo_id, "model")]
    assert (repo / "refs" / "main").read_text().strip() in history
    visible = {p.name for p in (repo / "revisions").iterdir() if not p.name.startswith(".")}
    assert set(history) <= visible
    for revision in visible:
        assert folder_digest(repo / "revisions" / revision)[:16] == revision
    return history


@pytest.mark.parametrize("repo_id", ["../escape", "ns/../../x", "/abs/path", "ns/na\0me", "ns/a\\b", "ns/.hidden",
                                     "ns/" + "x" * 97, "a/b/c", "ns/..", "ns/", "nons", "ns/with space"])
def test_names_that_leave_the_hub_are_refused(tmp_path, repo_id):
    hub = LocalHub(tmp_path / "hub")
    with pytest.raises(MarmotError, match="expected NAMESPACE/NAME"):
        hub.upload_folder(staged(tmp_path, "a"), repo_id, "model")
    with pytest.raises(MarmotError, match="expected NAMESPACE/NAME"):
        pull(repo_id, f"local:{tmp_path / 'hub'}", tmp_path / "out")
    assert not (tmp_path / "hub").exists() and not (tmp_path / "out").exists()


@pytest.mark.parametrize("revision", ["../../x", "main/../x", "/etc", "0" * 65, "XYZ", "ab\0cd"])
def test_revisions_that_are_not_digests_are_refused(tmp_path, revision):
    hub = LocalHub(tmp_path / "hub")
    hub.upload_folder(staged(tmp_path, "a"), "ns/m", "model")
    with pytest.raises(MarmotError, match="expected main or hex digits"):
        pull("ns/m", f"local:{tmp_path / 'hub'}", tmp_path / "out", revision=revision)


@pytest.mark.parametrize("step", ["copy", "rename revision", "history", "ref"])
def test_an_interrupted_publish_leaves_the_previous_revision_current(tmp_path, monkeypatch, step):
    hub = LocalHub(tmp_path / "hub")
    first, _ = hub.upload_folder(staged(tmp_path, "first"), "ns/m", "model")
    import marmot_hub.hub.local as local

    class Killed(BaseException):
        pass

    def dies(*args, **kwargs):
        raise Killed
    real_replace = os.replace
    if step == "copy":
        monkeypatch.setattr(local.shutil, "copytree", lambda src, dst: (os.makedirs(dst), dies()))
    elif step == "history":
        monkeypatch.setattr(local, "write_json_atomic", dies)
    else:
        which = "revisions" if step == "rename revision" else "refs"
        monkeypatch.setattr(local.os, "replace", lambda a, b: dies() if which in str(b) else real_replace(a, b))
    with pytest.raises(Killed):
        hub.upload_folder(staged(tmp_path, "second"), "ns/m", "model")
    monkeypatch.undo()
    assert hub.resolve("ns/m", "model")[1] == first
    consistent(hub, "ns/m")
    out = tmp_path / "pulled"
    assert pull("ns/m", f"local:{tmp_path / 'hub'}", out)["revision"] == first
    second, created = hub.upload_folder(staged(tmp_path, "second"), "ns/m", "model")  # the retry completes it
    assert created and hub.resolve("ns/m", "model")[1] == second != first
    assert consistent(hub, "ns/m")[-1] == second


def _publish_many(hub_path, tmp, who: str, n: int, start):
    hub = LocalHub(hub_path)
    folders = [staged(tmp, f"{who}-{i}") for i in range(n)]
    start.wait()  # both publishers race from the same moment
    for i, folder in enumerate(folders):
        hub.upload_folder(folder, "ns/shared", "model", f"{who} {i}")


def test_concurrent_publishes_keep_the_hub_consistent(tmp_path):
    ctx, n = multiprocessing.get_context("spawn"), 25
    start = ctx.Barrier(2)
    workers = []
    for who in ("a", "b"):
        (tmp_path / who).mkdir()
        workers.append(ctx.Process(target=_publish_many, args=(tmp_path / "hub", tmp_path / who, who, n, start)))
        workers[-1].start()
    for w in workers:
        w.join(120)
        assert w.exitcode == 0
    hub = LocalHub(tmp_path / "hub")
    history = consistent(hub, "ns/shared")
    assert len(history) == 2 * n  # every publish landed, none was lost to a race on history.json
    assert [e["parent"] for e in hub.history("ns/shared", "model")] == [None, *history[:-1]]


def test_a_pull_is_checked_against_the_revision(tmp_path):
    hub = LocalHub(tmp_path / "hub")
    revision, _ = hub.upload_folder(staged(tmp_path, "a"), "ns/m", "model")
    folder = hub.repo("ns/m", "model") / "revisions" / revision
    good = pull("ns/m", f"local:{tmp_path / 'hub'}", tmp_path / "good")
    assert good["revision"] == revision and verify(tmp_path / "good")["checksummed_files"] == 2
    (folder / "sub" / "weights.bin").write_bytes(b"changed in the hub")
    with pytest.raises(CorruptFile, match="not those of revision"):
        pull("ns/m", f"local:{tmp_path / 'hub'}", tmp_path / "bad")
    assert not (tmp_path / "bad").exists() and not list(tmp_path.glob(".bad*"))


@pytest.mark.parametrize("tamper, needle", [
    (lambda d: (d / "sub" / "weights.bin").write_bytes(b"x"), "sha256 differs"),
    (lambda d: (d / "notes.json").unlink(), "listed in marmot_checksums.json but missing"),
    (lambda d: (d / "extra.txt").write_text("x"), "not among the files"),
    (lambda d: (d / MANIFEST).write_text("{"), "unreadable checksums"),
    (lambda d: (d / MANIFEST).write_text(json.dumps({"sha256": {"../../etc/passwd": "00"}})), "not plainly inside"),
    (lambda d: (d / MANIFEST).unlink(), "lists no checksums"),
])
def test_verify_names_what_differs_from_the_checksums(tmp_path, tamper, needle):
    hub = LocalHub(tmp_path / "hub")
    hub.upload_folder(staged(tmp_path, "a"), "ns/m", "model")
    out = tmp_path / "pulled"
    pull("ns/m", f"local:{tmp_path / 'hub'}", out)
    shutil.copytree(out, tmp_path / "copy")
    tamper(tmp_path / "copy")
    with pytest.raises(MarmotError, match=needle):
        from marmot_hub.hub.checksums import verify_manifest
        verify_manifest(tmp_path / "copy")
