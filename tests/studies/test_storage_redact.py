"""A tune storage URL's password is never shown, in whatever form the URL carries it."""

from __future__ import annotations

import pytest

from swarmfield.studies.tune_storage import redact, redact_text


@pytest.mark.parametrize(
    ("url", "shown", "secret"),
    [
        ("postgresql://bob:s3cret@h/db", "postgresql://bob:***@h/db", "s3cret"),
        ("postgresql://bob:se@cret@h/db", "postgresql://bob:***@h/db", "se@cret"),  # '@' in the password
        ("postgresql://bob:s3:cr/et@h", "postgresql://bob:***@h", "s3:cr/et"),  # ':' and '/' in it
        ("postgresql://bob@h/db?password=s3cret", "postgresql://bob@h/db?password=***", "s3cret"),
        ("mysql://u@h/db?sslmode=x&PWD=zz9&a=1", "mysql://u@h/db?sslmode=x&PWD=***&a=1", "zz9"),
        ("mysql://u@h/db?passwd=a%40b#frag", "mysql://u@h/db?passwd=***#frag", "a%40b"),
        ("postgresql://bob:x1@h/db?password=y2", "postgresql://bob:***@h/db?password=***", "y2"),
    ],
)
def test_every_password_form_is_masked(url, shown, secret):
    assert redact(url) == shown
    assert secret not in redact(url)


@pytest.mark.parametrize(
    "url", ["sqlite:///t.db", "sqlite:///a.db?uri=true", "sqlite:////abs/x@y.db", "postgresql://h/db"]
)
def test_a_url_without_a_password_is_shown_as_given(url):
    assert redact(url) == url


def test_a_drivers_message_repeating_the_password_is_masked():
    url = "postgresql://bob:se@cret@h/db?password=q9q9"
    text = f"could not connect to {url}: password 'se@cret' (or q9q9) refused"
    got = redact_text(text, url)
    assert "se@cret" not in got and "q9q9" not in got and "cret" not in got, got


def test_tune_names_the_storage_masked_in_its_error(tmp_path, capsys):
    pytest.importorskip("optuna")
    from swarmfield.cli import main

    (tmp_path / "t.yaml").write_text(
        "scenario: case1\nseed: 7\nset: {duration: 0.2}\ntune:\n  parameters: {controller.k: {range: [1.0, 9.0]}}\n"
        "  objective: {metric: min_distance, direction: maximize}\n  trials: 2\n"
    )
    storage = "postgresql://bob:se@cret@127.0.0.1:1/db?password=s3cret"
    rc = main(["tune", str(tmp_path / "t.yaml"), "--out", str(tmp_path / "o"), "--workers", "0", "--storage", storage])
    err = capsys.readouterr().err
    assert rc == 2 and "--storage" in err and "tune.storage" not in err and "Traceback" not in err, err
    assert "cret" not in err and "s3cret" not in err and "bob:***@" in err, err


def test_an_empty_storage_option_is_refused_not_read_as_the_default(tmp_path, capsys):
    pytest.importorskip("optuna")
    from swarmfield.cli import main

    (tmp_path / "t.yaml").write_text(
        "scenario: case1\nseed: 7\nset: {duration: 0.2}\ntune:\n  parameters: {controller.k: {range: [1.0, 9.0]}}\n"
        "  objective: {metric: min_distance, direction: maximize}\n  trials: 2\n"
    )
    rc = main(["tune", str(tmp_path / "t.yaml"), "--out", str(tmp_path / "o"), "--workers", "0", "--storage", " "])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "--storage: is empty" in err[0], err
    assert not (tmp_path / "o").exists()
