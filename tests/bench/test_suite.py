import pytest

from fdi_bench.bench.suite import CALIBRATION_SEED_BASE, list_suites, load_suite
from fdi_bench.sim.scenario import ScenarioError


def test_the_paper_suite_covers_the_papers_cases():
    s = load_suite("paper")
    ids = {c.scenario.id for c in s.cases}
    for sid in (
        "paper",
        "front-persistent",
        "back-persistent",
        "simultaneous-equal",
        "simultaneous-unequal",
        "intermittent-pulses",
        "incipient",
        "oscillatory",
        "additive-bias",
        "kf-model-0.4",
        "kf-model-0.3",
        "kf-model-0.2",
    ):
        assert sid in ids
    kf = [c for c in s.cases if c.scenario.id.startswith("kf-model")]
    assert all(c.calibrations == ("recalibrated", "nominal") for c in kf)
    sweep = [c for c in s.cases if c.sweep]
    assert [c.scenario.faults[0].gamma for c in sweep] == [0.95, 0.9, 0.85, 0.8, 0.75, 0.7, 0.65]
    assert "paper" in list_suites()


def test_calibration_seeds_never_meet_evaluation_seeds():
    s = load_suite("paper").select(seeds=50)
    assert not set(s.evaluation_seeds) & set(s.calibration_seed_list)
    assert min(s.calibration_seed_list) == CALIBRATION_SEED_BASE


def test_dev_suite_shares_no_scenario_or_seed_with_the_reported_paper_suite():
    dev, paper = load_suite("dev"), load_suite("paper")
    assert {c.scenario.id for c in dev.cases}.isdisjoint(c.scenario.id for c in paper.cases)
    dev_seeds = set(dev.evaluation_seeds) | set(dev.calibration_seed_list)
    paper_seeds = set(paper.evaluation_seeds) | set(paper.calibration_seed_list)
    assert dev.evaluation_seeds == [100, 101, 102, 103] and dev_seeds.isdisjoint(paper_seeds)
    assert all(c.scenario.ranges for c in dev.cases)  # fault sizes and onsets are drawn
    assert "dev" in list_suites()


def test_first_seed_moves_evaluation_and_calibration_seeds_and_survives_select(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text("seeds = 2\nfirst_seed = 7\ncalibration_seeds = 1\n[[cases]]\nscenario = 'paper'")
    s = load_suite(p).select(seeds=3)
    assert s.evaluation_seeds == [7, 8, 9]
    assert s.calibration_seed_list == [CALIBRATION_SEED_BASE + 7]


def test_calibration_duration_is_read_and_survives_select(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text("calibration_duration = 3600\n[[cases]]\nscenario = 'paper'")
    assert load_suite(p).select(seeds=1).calibration_duration == 3600.0
    assert load_suite("dev").calibration_duration is None
    # The default suite flies 2 x 730 s settled per calibration scenario: 2 allowed alarms
    # at half its budget per motor, so that its levels need no fitted tail.
    paper = load_suite("paper")
    hours = paper.calibration_seeds * (paper.calibration_duration - paper.settling) / 3600
    assert paper.false_alarm_budget / 2 * hours >= 2.0


def test_select_filters_by_id_or_group_and_names_unknown_ones():
    s = load_suite("paper")
    assert {c.scenario.id for c in s.select(scenarios=["simultaneous"]).cases} == {
        "simultaneous-equal",
        "simultaneous-unequal",
    }
    with pytest.raises(ScenarioError, match="did you mean 'incipient'"):
        s.select(scenarios=["incipent"])


@pytest.mark.parametrize(
    "text, key, fragment",
    [
        ("seeds = 0\n[[cases]]\nscenario = 'paper'", "seeds", ">= 1"),
        ("seeds = 'many'\n[[cases]]\nscenario = 'paper'", "seeds", "integer"),
        ("sedes = 3\n[[cases]]\nscenario = 'paper'", "sedes", "did you mean 'seeds'"),
        ("[[cases]]\nscenario = 'nosuch'", "cases[0].scenario", "unknown scenario id"),
        ("[[cases]]\ngroup = 'x'", "cases[0].scenario", "is required"),
        (
            "[[cases]]\nscenario = 'paper'\ncalibration = ['best']",
            "cases[0].calibration",
            "recalibrated, nominal",
        ),
        (
            "[decision]\nrule = 'mean'\n[[cases]]\nscenario = 'paper'",
            "decision.rule",
            "max, quantile",
        ),
        ("[decision]\nmargin = 0\n[[cases]]\nscenario = 'paper'", "decision.margin", "> 0"),
        ("settling = 200\n[[cases]]\nscenario = 'paper'", "settling", "before the end"),
        ("description = 'no cases'", "cases", "no cases"),
        (
            "[[sweeps]]\nscenario = 'paper'\nset = { 'faults[1].gamma' = [1.5] }",
            "sweeps[0].set",
            "faults[1].gamma",
        ),
        (
            "[[sweeps]]\nscenario = 'paper'\nset = { 'plant.K_f' = [] }",
            "sweeps[0].set.plant.K_f",
            "non-empty",
        ),
        ("[[cases]]\nscenario = 'paper'\n[[cases]]\nscenario = 'paper'", "cases", "twice"),
        ("seeds = = 3", "", "TOML syntax error"),
        ("first_seed = -1\n[[cases]]\nscenario = 'paper'", "first_seed", ">= 0"),
        ("evaluators = ['nosuch']\n[[cases]]\nscenario = 'paper'", "evaluators", "unknown"),
        ("evaluators = ['cusum[z=1]']\n[[cases]]\nscenario = 'paper'", "evaluators", "allowed: k"),
        (
            "calibration_duration = 10.0\n[[cases]]\nscenario = 'paper'",
            "calibration_duration",
            "not after the settling time",
        ),
        (
            "calibration_duration = -1\n[[cases]]\nscenario = 'paper'",
            "calibration_duration",
            "> 0",
        ),
        (
            "calibration_duration = 'long'\n[[cases]]\nscenario = 'paper'",
            "calibration_duration",
            "number",
        ),
        ("version = 0\n[[cases]]\nscenario = 'paper'", "version", ">= 1"),
        ("version = 1.5\n[[cases]]\nscenario = 'paper'", "version", "integer"),
        ("version = '2'\n[[cases]]\nscenario = 'paper'", "version", "an integer"),
        # A label on two lines would split the group's table; an escape rewrites a terminal.
        ('[[cases]]\nscenario = "paper"\ngroup = "a\\n| b"', "cases[0].group", "one line"),
        ('[[cases]]\nscenario = "paper"\ngroup = "a\\u001b[2J"', "cases[0].group", "one line"),
        (
            '[[sweeps]]\nscenario = "paper"\nname = "x\\ny"\nset = { "plant.K_f" = [1] }',
            "sweeps[0].name",
            "printable",
        ),
    ],
)
def test_bad_suite_files_name_the_file_and_key(tmp_path, text, key, fragment):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(ScenarioError) as info:
        load_suite(p)
    msg = str(info.value)
    assert msg.startswith(str(p)) and fragment in msg
    if key:
        assert f": {key}" in msg


def test_every_builtin_suite_carries_a_version_and_select_keeps_it():
    for sid in list_suites():
        suite = load_suite(sid)
        assert isinstance(suite.version, int) and suite.version >= 1, sid
        assert suite.select(seeds=1).version == suite.version
        assert suite.label == f"{sid} v{suite.version}"


def test_the_suite_version_is_in_the_meta_and_the_report(tmp_path):
    from fdi_bench.bench.harness import run_suite
    from fdi_bench.report import markdown_report

    (tmp_path / "short.toml").write_text("duration = 2.0\nsample_period = 1e-3\n")
    body = 'seeds = 1\ncalibration_seeds = 1\nsettling = 1.0\ndetectors = ["diff-residual"]\n'
    body += '[[cases]]\nscenario = "short.toml"\n'
    (tmp_path / "v.toml").write_text("version = 7\n" + body)
    (tmp_path / "u.toml").write_text(body)
    versioned = run_suite(load_suite(tmp_path / "v.toml"), progress=False, checks=False)
    assert versioned.meta["suite_version"] == 7
    assert markdown_report(versioned).splitlines()[0].endswith("`v` version 7")
    plain = run_suite(load_suite(tmp_path / "u.toml"), progress=False, checks=False)
    assert plain.meta["suite_version"] is None
    assert markdown_report(plain).splitlines()[0].endswith("`u` (unversioned)")


def test_a_scenario_the_suite_lacks_becomes_a_case_of_its_own(tmp_path):
    s = load_suite("dev")
    assert "paper" not in {c.scenario.id for c in s.cases}
    picked = s.select(scenarios=["persistent", "paper"])
    assert [c.group for c in picked.cases] == ["persistent", "paper"]
    extra = picked.cases[-1]
    assert extra.scenario.id == "paper" and extra.label == "paper"
    (tmp_path / "short.toml").write_text("duration = 5.0\n")
    with pytest.raises(ScenarioError, match="not past the suite's settling time"):
        s.select(scenarios=[str(tmp_path / "short.toml")])
    (tmp_path / "long.toml").write_text("duration = 40.0\n")
    assert s.select(scenarios=[str(tmp_path / "long.toml")]).cases[0].scenario.duration == 40.0


def test_loading_the_default_suite_leaves_scipy_stats_unimported():
    # scipy.stats takes about 0.5 s to import, and every `fdi-bench run` loads its suite
    # before any work starts: the functions that need it import it themselves.
    import subprocess
    import sys

    code = (
        "import sys; from fdi_bench.bench.suite import load_suite; load_suite('paper'); "
        "print('scipy.stats' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)  # fmt: skip
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == "False"
