"""docs/results.md's tables and the README's paper summary are what the JSON in
benchmarks/results/ gives (`python -m benchmarks.results_doc` rewrites them); no Ray."""

from benchmarks import results_doc
from benchmarks.lib.markdown import num, replace_block


def test_committed_docs_match_their_json():
    texts, missing = results_doc.render()
    assert not missing, f"generated blocks without markers: {missing}"
    stale = [str(p) for p, text in texts.items() if p.read_text() != text]
    assert not stale, f"stale: {stale}; run python -m benchmarks.results_doc"


def test_only_the_block_is_rewritten():
    text = "a\n<!-- generated: t -->\nold\n<!-- /generated: t -->\nb\n"
    assert replace_block(text, "t", "new\n") == \
        "a\n<!-- generated: t -->\nnew\n<!-- /generated: t -->\nb\n"


def test_numbers_round_halves_up_with_a_minus_sign():
    assert (num(380.5, 0), num(0.915), num(-0.2168), num(-0.001)) == ("381", "0.92", "−0.22",
                                                                       "0.00")


def test_check_fails_on_a_stale_block_and_a_rewrite_fixes_it(tmp_path, monkeypatch):
    doc = tmp_path / "doc.md"
    doc.write_text("prose\n<!-- generated: t -->\n| old |\n<!-- /generated: t -->\n")
    monkeypatch.setattr(results_doc, "REPO", tmp_path)
    monkeypatch.setattr(results_doc, "BLOCKS", {doc: {"t": lambda: "| new |"}})
    assert results_doc.main(["--check"]) == 1
    assert results_doc.main([]) == 0
    assert results_doc.main(["--check"]) == 0
    assert doc.read_text() == "prose\n<!-- generated: t -->\n| new |\n<!-- /generated: t -->\n"
