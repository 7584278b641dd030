"""partgrasp keys create / list / revoke: the key is printed once and only its hash stored."""

from db import open_store
from server.auth import hash_key
from server.cli import main


def test_keys_create_list_revoke(tmp_path, capsys):
    home = str(tmp_path / "home")
    assert main(["--home", home, "keys", "create", "--role", "tutor", "--label", "ann"]) == 0
    captured = capsys.readouterr()
    key = captured.out.strip()
    assert key.startswith("pg_") and len(key) > 40 and "shown only now" in captured.err
    with open_store(home) as store:
        (row,) = store.list_api_keys()
        assert row.key_hash == hash_key(key) and row.role == "tutor" and row.label == "ann"
        assert key not in (row.key_hash, row.label)
    assert main(["--home", home, "keys", "list"]) == 0
    out = capsys.readouterr().out
    assert "tutor" in out and "active" in out and key not in out
    assert main(["--home", home, "keys", "revoke", str(row.id)]) == 0
    assert main(["--home", home, "keys", "list"]) == 0
    assert "revoked" in capsys.readouterr().out
    assert main(["--home", home, "keys", "revoke", "99"]) == 2
    assert "no API key with id 99" in capsys.readouterr().err


def test_bad_role_and_ports(tmp_path, capsys):
    home = str(tmp_path / "home")
    try:
        main(["--home", home, "keys", "create", "--role", "root"])
    except SystemExit as exc:
        assert exc.code == 2
    assert main(["--home", home, "serve", "--api-port", "70000"]) == 2
    assert "--api-port must be between 0 and 65535" in capsys.readouterr().err
