"""report / validate / export / dashboard from the command line: outputs, round trips, errors."""

from __future__ import annotations

import html
import http.client
import json
import socket
import subprocess
import sys
import time
import urllib.request

import pandas as pd
import pytest
import yaml

from agent import Params, run_suite
from reports import DEFAULT_DRAWS, Validation
from tests.conftest import one_line_error
from tests.tuning.conftest import TINY
from tuning import (
    HOLDOUT_FIRST_DRAW,
    choose,
    load_study,
    parse_study,
    run_study,
    stored_holdout,
    stored_pick,
    stored_spec,
    trial_params,
)


def test_report_prints_its_path_and_honours_trial(made, cli, tmp_path):
    out = tmp_path / "r3"
    code, stdout, _ = cli("report", "--study", made.name, "--storage", made.url, "--out", out,
                          "--trial", 3, "-q")
    assert code == 0 and stdout.strip() == str((out / "index.html").resolve())
    pareto = pd.read_csv(out / "pareto.csv")
    assert "trial 3, chosen with --trial" in (out / "index.html").read_text()
    assert 3 not in pareto.loc[pareto["chosen"], "number"].tolist() or pareto["chosen"].sum() == 1
    by_env = pd.read_csv(out / "by_env_chosen.csv")
    assert by_env.iloc[-1]["MH"] == pytest.approx(made.study().trials[3].values[0])


def test_export_round_trip(made, cli, tmp_path):
    path = tmp_path / "best.yaml"
    code, _, _ = cli("export", "--study", made.name, "--storage", made.url, "-o", path, "-q")
    assert code == 0
    study = made.study()
    chosen = choose(study, stored_spec(study).selection)
    params = Params.from_yaml(path)
    assert params == trial_params(chosen)
    doc = yaml.safe_load(path.read_text())
    prov = doc["provenance"]
    assert prov["study"] == made.name and prov["trial"] == chosen.number
    assert prov["values"] == {"MH": chosen.values[0], "MWG": chosen.values[1]}
    assert prov["constraints"] == chosen.constraints
    assert prov["fingerprint"] == study.user_attrs["fingerprint"]
    assert prov["gw_tune"] and prov["date"]

    # `simulate --params best.yaml` runs exactly those parameters
    code, out, _ = cli("simulate", "--params", path, "--envs", "ES20M5,ES20M20", "--format", "json",
                       "-q")
    assert code == 0
    direct = run_suite(params, iterations=params.iterations, draws=1, envs=("ES20M5", "ES20M20"))
    assert [row["MH"] for row in json.loads(out)] == direct["MH"].tolist()

    # a study's `fixed:` takes the file unchanged
    spec = parse_study({**TINY, "suite": {**TINY["suite"], "iterations": params.iterations},
                        "fixed": doc}, source="fixed.yaml")
    assert spec.fixed == params


def test_export_to_stdout(made, cli):
    code, out, _ = cli("export", "--study", made.name, "--storage", made.url, "--trial", 2,
                       "-o", "-")
    assert code == 0 and yaml.safe_load(out)["provenance"]["trial"] == 2


def test_validate_command(made, cli):
    code, out, err = cli("validate", "--study", made.name, "--storage", made.url, "--draws", 3,
                         "--format", "json")
    assert code == 0
    data = json.loads(out)
    assert data["draws"] == [HOLDOUT_FIRST_DRAW + i for i in range(3)]
    assert data["trial"] == stored_pick(made.study()).trial
    assert data["sentence"].startswith("On 3 held-out draws the chosen set has")
    assert {row["set"] for row in data["per_draw"]} == {"chosen", "initial", "paper-final"}
    assert {row["metric"] for row in data["differences"]} >= {"MH", "MWG", "deaths"}
    code, out, _ = cli("validate", "--study", made.name, "--storage", made.url, "--draws", 2,
                       "--seed", 99)
    assert code == 0 and "chosen − paper-final" in out and "ci95_low" in out
    assert "On 2 held-out draws" in out and "death rates" in out


@pytest.mark.parametrize("command", ["report", "validate", "export"])
def test_unknown_study(command, made, cli, tmp_path):
    extra = ["-o", tmp_path / "x.yaml"] if command == "export" else []
    code, _, err = cli(command, "--study", "rap", "--storage", made.url, *extra)
    assert code == 1 and "no study named `rap`" in one_line_error(err)


def test_no_feasible_trial(cli, tmp_path):
    data = {**TINY, "name": "hopeless", "constraints": {"deaths": -1}, "baselines": []}
    path = tmp_path / "hopeless.yaml"
    path.write_text(yaml.safe_dump(data))
    url = str(tmp_path / "h.journal")
    run_study(load_study(str(path)), storage_url=url, trials=2)
    for args in (["report"], ["export", "-o", tmp_path / "x.yaml"], ["validate"]):
        code, _, err = cli(*args, "--study", "hopeless", "--storage", url)
        assert code == 1 and "has no feasible trial" in one_line_error(err)
    assert not (tmp_path / "x.yaml").exists()


def test_unwritable_output(made, cli, tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a directory")
    code, _, err = cli("report", "--study", made.name, "--storage", made.url,
                       "--out", blocker / "r")
    assert code == 1 and "cannot write the report" in one_line_error(err)
    code, _, err = cli("export", "--study", made.name, "--storage", made.url,
                       "-o", blocker / "b.yaml")
    assert code == 1 and "cannot write" in one_line_error(err)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_dashboard_serves_the_study(made):
    port = free_port()
    proc = subprocess.Popen([sys.executable, "-m", "gw_tune.cli", "dashboard", "--study", made.name,
                             "--storage", made.url, "--port", str(port)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        url = proc.stdout.readline().strip()
        assert url.startswith(f"http://127.0.0.1:{port}/dashboard/studies/")
        deadline = time.monotonic() + 30
        while True:
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/studies", timeout=2) as r:
                    studies = json.load(r)["study_summaries"]
                break
            except OSError:
                assert proc.poll() is None and time.monotonic() < deadline, proc.stderr.read()
                time.sleep(0.3)
        assert [s["study_name"] for s in studies] == [made.name]
        with urllib.request.urlopen(url, timeout=5) as page:
            assert page.status == 200
    finally:
        proc.terminate()
        proc.wait(timeout=10)


@pytest.fixture
def dashboard(made):
    """A running `gw-tune dashboard` on the made study, answering; its port."""
    port = free_port()
    proc = subprocess.Popen([sys.executable, "-m", "gw_tune.cli", "dashboard", "--study", made.name,
                             "--storage", made.url, "--port", str(port), "-q"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().startswith(f"http://127.0.0.1:{port}/"), proc.stderr.read()
        yield port
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def get(port: int, path: str, *, accept_encoding: str | None = None) -> tuple[int, bytes]:
    """GET `path` with exactly the headers given (http.client adds Accept-Encoding otherwise)."""
    connection = http.client.HTTPConnection("127.0.0.1", port, timeout=30)
    try:
        connection.putrequest("GET", path, skip_accept_encoding=True)
        if accept_encoding is not None:
            connection.putheader("Accept-Encoding", accept_encoding)
        connection.endheaders()
        response = connection.getresponse()
        return response.status, response.read()
    finally:
        connection.close()


def test_a_half_sent_request_holds_up_no_other_client(dashboard):
    """The server answered one connection at a time: a client that sent half a request (a
    slow or stuck one) blocked every other until it closed."""
    with socket.create_connection(("127.0.0.1", dashboard)) as half:
        half.sendall(f"GET /api/studies HTTP/1.1\r\nHost: 127.0.0.1:{dashboard}\r\n".encode())
        status, body = get(dashboard, "/api/studies")
        assert status == 200 and b"study_summaries" in body


def test_static_files_without_accept_encoding(dashboard):
    """Without an Accept-Encoding header they answered 500 (optuna-dashboard's KeyError)."""
    for path, expected in [("/static/bundle.js", 200), ("/favicon.ico", 200),
                           ("/static/no-such-file.js", 404)]:
        for accept_encoding in (None, "gzip", "identity"):
            status, body = get(dashboard, path, accept_encoding=accept_encoding)
            assert status == expected, (path, accept_encoding, body[:500])
            assert b"Traceback" not in body and b"KeyError" not in body


def test_the_dashboard_serves_many_clients_at_once_and_no_file_outside(dashboard):
    """500 requests from 50 threads all answered; a path out of the static folder serves
    nothing."""
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(50) as pool:
        statuses = list(pool.map(lambda _: get(dashboard, "/api/studies")[0], range(500)))
    assert statuses == [200] * 500
    for path in ("/static/../_app.py", "/static/%2e%2e/_app.py", "/static/..%2f_app.py",
                 "/static//etc/passwd"):
        status, body = get(dashboard, path)
        assert status in (403, 404) and b"import" not in body, (path, status)


@pytest.mark.parametrize("port", ["0", "70000"])
def test_dashboard_port_is_checked(made, cli, port):
    code, out, err = cli("dashboard", "--study", made.name, "--storage", made.url, "--port", port)
    assert code == 2 and "--port must be between 1 and 65535" in one_line_error(err) and out == ""


def test_dashboard_without_its_extra_says_which_to_install(made, cli, monkeypatch):
    monkeypatch.setitem(sys.modules, "optuna_dashboard", None)  # `import optuna_dashboard` fails
    code, out, err = cli("dashboard", "--study", made.name, "--storage", made.url)
    assert code == 2 and out == ""
    assert "needs the `dashboard` extra" in one_line_error(err) and "'.[dashboard]'" in err


def test_size_rules_live_in_the_library(made, cli):
    """validate's and confirm's limits are the library's (ConfigError); the commands exit 2."""
    from reports import validate
    from tuning import ConfigError, run_race

    study = made.study()
    spec = stored_spec(study)
    with pytest.raises(ConfigError, match="--draws must be >= 2"):
        validate(spec, Params.preset("paper-final"), draws=1)
    with pytest.raises(ConfigError, match="--blocks must be >= 1"):
        run_race(spec, study, blocks=0)
    for args, message in ((["validate", "--draws", 1], "--draws must be >= 2"),
                          (["confirm", "--blocks", 0], "--blocks must be >= 1")):
        code, out, err = cli(*args, "--study", made.name, "--storage", made.url)
        assert code == 2 and message in one_line_error(err) and out == ""


def test_the_main_command_ends_with_the_headline_and_stores_the_test(made, cli):
    study = made.study()
    pick = stored_pick(study)
    record = stored_holdout(study, pick.trial, TINY["suite"]["seed"], DEFAULT_DRAWS)
    assert record is not None and record["headline"].startswith(f"The pick (trial {pick.trial})")
    # Run again: nothing to add, the race and the test are read back, the same headline printed.
    code, out, err = cli("--study", str(made.spec_path), "--storage", made.url, "--trials", "10")
    assert code == 0, err
    assert out.strip().splitlines()[-1] == record["headline"]
    assert "stored in the study, read back" in err


def test_show_and_the_report_lead_with_the_headline(made, cli):
    study = made.study()
    record = stored_holdout(study, stored_pick(study).trial, TINY["suite"]["seed"], DEFAULT_DRAWS)
    code, out, _ = cli("show", "--study", made.name, "--storage", made.url)
    assert code == 0 and out.splitlines()[0] == record["headline"]
    page = (made.report / "index.html").read_text()
    assert f'<p id="headline" class="headline">{html.escape(record["headline"])}</p>' in page
    assert "t-validation-per-draw" not in page  # the per-draw rows are in the CSV only
    assert len(pd.read_csv(made.report / "validation_per_draw.csv")) == 3 * DEFAULT_DRAWS


def test_validate_stores_its_test_and_reads_it_back(made, cli):
    args = ("validate", "--study", made.name, "--storage", made.url, "--draws", 4, "--format",
            "json")
    code, first, err = cli(*args)
    assert code == 0 and "fresh draws" in err
    code, second, err = cli(*args)
    assert code == 0 and "read back" in err
    assert json.loads(second) == json.loads(first)  # MTI included: the stored runs themselves
    assert "detectable" in {k for row in json.loads(first)["differences"] for k in row}


def _validation(mh: tuple[float, float, float], mwg: tuple[float, float, float],
                deaths: tuple[int, int], sd: float = 0.3) -> Validation:
    rows = [{"metric": m, "difference": d, "ci95_low": lo, "ci95_high": hi, "sd": sd,
             "objective": o, "verdict": v, "detectable": 0.06}
            for m, (d, lo, hi), o in (("MH", mh, "maximize"), ("MWG", mwg, "minimize"))
            for v in [("better" if (lo > 0 if o == "maximize" else hi < 0)
                       else "worse" if (hi < 0 if o == "maximize" else lo > 0)
                       else "no detectable difference")]]
    rates = pd.DataFrame([{"set": "chosen", "deaths": deaths[0], "runs": 1800},
                          {"set": "paper-final", "deaths": deaths[1], "runs": 1800}])
    return Validation(2020, tuple(range(200)), pd.DataFrame(), pd.DataFrame(rows), rates, "", 7)


def test_headline_wording():
    better = _validation((0.092, 0.052, 0.132), (-0.059, -0.101, -0.018), (76, 97))
    assert better.headline() == (
        "The pick (trial 7) is better than paper-final in MH by +0.092 [+0.052, +0.132] and in "
        "MWG by -0.059 [-0.101, -0.018] on 200 fresh draws (95 % intervals), with 21 fewer "
        "deaths (76 against 97 of 1,800 runs).")
    unclear = _validation((0.062, 0.015, 0.108), (-0.035, -0.079, 0.009), (97, 97)).headline()
    assert unclear.startswith("The pick (trial 7) is not shown better than paper-final in every "
                              "objective on 200 fresh draws: MH +0.062 [+0.015, +0.108] (better); "
                              "MWG -0.035 [-0.079, +0.009] (no detectable difference)")
    assert "detect differences of about 0.060 in MH and 0.060 in MWG" in unclear
    assert unclear.endswith("with as many deaths (97 of 1,800 runs each).")
    itself = _validation((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (97, 97), sd=0.0).headline()
    assert "paper-final's own parameter set" in itself
