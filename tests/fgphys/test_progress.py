import io

from fgphys.progress import MIN_ITEMS, ProgressBar


def test_bar_redraws_in_place_once_a_percent_and_ends_its_line():
    out = io.StringIO()
    bar = ProgressBar("clip.mp4: detecting", out, force=True)
    total = 4 * MIN_ITEMS
    for done in range(1, total + 1):
        bar(done, total)
    bar.close()
    text = out.getvalue()
    assert text.count("\r") == 101 and text.endswith("100% (1200/1200)\n")
    assert "[" + "#" * 30 + "]" in text


def test_no_bar_for_short_work_unknown_totals_or_a_pipe():
    for total, force in ((MIN_ITEMS - 1, True), (0, True), (10 * MIN_ITEMS, False)):
        out = io.StringIO()  # not a terminal
        bar = ProgressBar("x", out, force=force)
        bar(1, total)
        bar.close()
        assert out.getvalue() == ""
