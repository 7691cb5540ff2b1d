"""Provenance: every run records the machine its float bits came from (issue 32)."""

import json

from proxrl import train
from proxrl.provenance import ISA_FLAGS, isa_level, machine


def test_isa_level_is_the_highest_vector_instruction_set():
    assert isa_level(frozenset({"sse4_2", "avx", "avx2", "fma", "avx512f"})) == "avx512"
    assert isa_level(frozenset({"sse4_2", "avx", "avx2", "fma"})) == "avx2"
    assert isa_level(frozenset({"sse4_2", "avx"})) == "avx"
    assert isa_level(frozenset({"sse4_2"})) == "sse4_2"
    assert isa_level(frozenset({"neon"})) == "other"


def test_machine_names_cpu_flags_and_xla_flags(monkeypatch):
    monkeypatch.setenv("XLA_FLAGS", "--xla_cpu_max_isa=AVX2")
    m = machine()
    assert set(m) == {"arch", "cpu", "vendor", "isa", "flags", "xla_flags"}
    assert m["xla_flags"] == "--xla_cpu_max_isa=AVX2"
    assert set(m["flags"].split()) <= set(ISA_FLAGS)
    if m["arch"] == "x86_64":
        assert m["isa"] in ("avx512", "avx2", "avx", "sse4_2") and m["cpu"] != "unknown"


def test_config_json_and_checkpoint_record_the_machine(small, tmp_path):
    """The run's config.json and its checkpoint carry the machine beside the package versions."""
    from proxrl.checkpoint import latest_checkpoint, load_checkpoint

    train(small(run_dir=str(tmp_path / "run"), total_steps=256))
    meta = json.loads((tmp_path / "run" / "config.json").read_text())
    assert meta["machine"] == machine() and "jax" in meta["versions"]
    ckpt = load_checkpoint(latest_checkpoint(tmp_path / "run" / "checkpoints"))
    assert ckpt["meta"]["machine"] == machine()
