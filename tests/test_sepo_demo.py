"""``xnav demo``: simulate, navigate from an offset prior, print the table against the truth."""

def test_navigation_demo_runs(capsys):
    from xnav.cli import demo

    # a 3-hour span instead of the default 12 h keeps this at ~10 s
    rc = demo.main(["--no-progress", "--start", "2017-09-05T05:00:00", "--passes", "1"])
    out = capsys.readouterr().out
    assert rc == 0
    assert "prior = truth + (a 40 m" in out
    assert "error vs truth" in out and "error (3 sigma)" in out and "error / sigma" in out
    assert "3-sigma state errors at t0" in out and "state error vs truth" in out
