"""Ctrl-C early: noted from train's first line (start-up and compilation included) and acknowledged at once; a
run stopped before its first checkpoint starts again from generation 0 on --resume; `functions` answers
Ctrl-C with one line and exit code 130."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest
from run_metrics import metrics

from evojax_rl import runner
from evojax_rl.cli import main

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# A sweep, so that the seed directories are covered too.
CONFIG = {"task": "cartpole", "solver": "cma_es", "pop_size": 8, "hidden": [4], "generations": 4, "eval_every": 2,
          "eval_episodes": 2, "seeds": [0, 1]}
FLAGS = ["--task", "cartpole", "--solver", "cma_es", "--pop-size", "8", "--hidden", "4", "--generations", "4",
         "--eval-every", "2", "--eval-episodes", "2", "--seeds", "0-1"]


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    run_dir = str(tmp_path_factory.mktemp("whole") / "run")
    runner.train(CONFIG, run_dir, log=lambda line: None)
    return run_dir


def sigint_inside(monkeypatch, name: str) -> None:
    """``runner.<name>`` first delivers a real SIGINT to this process, then does its work."""
    real = getattr(runner, name)

    def wrapped(*args, **kwargs):
        signal.raise_signal(signal.SIGINT)
        return real(*args, **kwargs)

    monkeypatch.setattr(runner, name, wrapped)


def test_sigint_during_start_up_stops_before_anything_is_written(tmp_path, monkeypatch, capsys):
    sigint_inside(monkeypatch, "prepare")     # building the task: before train used to install its handler
    handler = signal.getsignal(signal.SIGINT)
    run_dir = str(tmp_path / "run")
    with pytest.raises(runner.Interrupted) as stopped:
        runner.train(CONFIG, run_dir, log=lambda line: None)
    assert str(stopped.value) == "stopped by SIGINT before training started; nothing was written"
    assert stopped.value.generation is None and not os.path.exists(run_dir)
    assert signal.getsignal(signal.SIGINT) is handler                       # the handlers are given back
    assert main(["train", *FLAGS, "--out", run_dir]) == 130
    lines = capsys.readouterr().out.splitlines()
    assert lines.count("evojax-rl: SIGINT received: stopping before the run starts") == 1   # acknowledged once
    assert "evojax-rl: stopped by SIGINT before training started; nothing was written" in lines
    assert not os.path.exists(run_dir)


def test_a_run_killed_before_its_first_checkpoint_restarts_on_resume(uninterrupted, tmp_path, monkeypatch, capsys):
    """Killed while its first chunk compiled (here: the generation raises), a run leaves config.json and empty
    metrics; --resume used to refuse it ("no checkpoint"); it now starts from generation 0 with that config."""
    def killed(*args, **kwargs):
        raise MemoryError("killed while compiling")

    monkeypatch.setattr(runner, "evolve", killed)
    monkeypatch.chdir(tmp_path)
    with pytest.raises(MemoryError):
        main(["train", *FLAGS, "--out", "run"])
    assert sorted(os.listdir("run")) == ["config.json", "seed_0", "seed_1"]
    with pytest.raises(SystemExit) as refused:
        main(["eval", "run"])
    assert str(refused.value) == ("evojax-rl: error: run has no checkpoint yet (its run stopped before the first one, "
                                  "or has not reached it): evojax-rl train --resume run trains it from generation 0")
    monkeypatch.undo()
    monkeypatch.chdir(tmp_path)
    capsys.readouterr()
    assert main(["train", "--resume", "run"]) == 0
    out = capsys.readouterr().out
    assert ("resuming run: no checkpoint yet (it stopped before its first), starting it from generation 0 with its "
            "config.json\n") in out
    for seed in ("seed_0", "seed_1"):
        assert metrics(os.path.join("run", seed)) == metrics(os.path.join(uninterrupted, seed))


def test_sigint_while_compiling_is_acknowledged_at_once_and_stops_after_the_first_checkpoint(tmp_path):
    run_dir = tmp_path / "run"
    # 40 generations: the run is still compiling or in its first chunks when the signal arrives.
    process = subprocess.Popen(
        [sys.executable, "-m", "evojax_rl", "train", "--task", "cartpole", "--solver", "openai_es", "--pop-size", "12",
         "--hidden", "5", "--generations", "40", "--eval-every", "2", "--eval-episodes", "3", "--out", "run"],
        cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    deadline = time.time() + 120
    while not (run_dir / "config.json").exists() and time.time() < deadline and process.poll() is None:
        time.sleep(0.01)
    process.send_signal(signal.SIGINT)
    sent, arrivals = time.time(), []     # (seconds after the signal, line)
    for line in process.stdout:
        arrivals.append((time.time() - sent, line.rstrip()))
    process.wait(timeout=120)
    out = "\n".join(line for _, line in arrivals)
    if process.returncode == 0:
        pytest.skip("the run finished before the signal arrived")
    assert process.returncode == 130, out
    lines = out.splitlines()
    acknowledged = [line for line in lines if line.startswith("evojax-rl: SIGINT received: ")]
    assert acknowledged in (
        ["evojax-rl: SIGINT received: stopping after the first chunk's checkpoint (compiling now); Ctrl-C again "
         "stops at once"],
        ["evojax-rl: SIGINT received: stopping after the running chunk's checkpoint; Ctrl-C again stops at once"]), out
    if "compiling now" in acknowledged[0]:   # said at once, not once the compilation had ended
        said = next(after for after, line in arrivals if line == acknowledged[0])
        progress = next(after for after, line in arrivals if line.startswith("generation "))
        # (measured: 0.005 s after the signal, the first generation 6.7 s after it, on a 2-core CPU)
        assert said < 0.5 * progress, arrivals
    assert lines[-1].startswith("evojax-rl: stopped by SIGINT after generation "), out
    assert lines[-1].endswith("; checkpoint written, continue with: evojax-rl train --resume run"), out
    assert "Traceback" not in out


def test_a_signal_after_the_first_live_generation_is_not_acknowledged_as_compiling(tmp_path):
    """One chunk of 6 generations with live reports: a SIGINT at generation 3 comes after the compilation, inside
    the first chunk, and is acknowledged as stopping after the running chunk's checkpoint."""
    said = []

    def live(status):
        if status["generation"] == 3:
            signal.raise_signal(signal.SIGINT)

    config = {"task": "cartpole", "solver": "cma_es", "pop_size": 8, "hidden": [4], "generations": 12,
              "eval_every": 6, "eval_episodes": 2}
    with runner.StopRequest(notify=said.append) as stop:
        with pytest.raises(runner.Interrupted, match="^stopped by SIGINT after generation 6$"):
            runner.train(config, str(tmp_path / "run"), log=lambda line: None, live=live, stop=stop)
        deadline = time.time() + 10          # (the acknowledgement comes from the watcher thread)
        while not said and time.time() < deadline:
            time.sleep(0.01)
    assert said == ["evojax-rl: SIGINT received: stopping after the running chunk's checkpoint; Ctrl-C again "
                    "stops at once"]


def default_sigint():
    """In the child: SIGINT's default action. An xdist worker ignores SIGINT, a child inherits that, and Python
    installs its KeyboardInterrupt handler only where SIGINT is not ignored (as a terminal's Ctrl-C finds it)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def test_functions_answers_ctrl_c_with_one_line():
    # 50,000 generations: a few seconds of each solver's run, so the table is still being made when the signal
    # lands after its header, however fast the machine and however warm the compilation cache (at 3,000 the
    # whole table could finish first).
    process = subprocess.Popen(
        [sys.executable, "-m", "evojax_rl", "functions", "--functions", "sphere", "--generations", "50000"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=default_sigint)
    while process.poll() is None and not process.stdout.readline().startswith("| solver |"):
        pass
    process.send_signal(signal.SIGINT)
    out, err = process.communicate(timeout=120)
    assert process.returncode == 130, err
    assert "Traceback" not in err, err
    assert err.splitlines()[-1] == ("evojax-rl functions: interrupted (Ctrl-C); the rows above are the runs that "
                                    "finished")


def wrapper_script(directory) -> str:
    """The console script pip writes for pyproject's [project.scripts] entry, at DIRECTORY/evojax-rl."""
    import tomllib

    with open(os.path.join(ROOT, "pyproject.toml"), "rb") as file:
        module, function = tomllib.load(file)["project"]["scripts"]["evojax-rl"].split(":")
    path = os.path.join(directory, "evojax-rl")
    with open(path, "w") as file:
        file.write(f"import re\nimport sys\nfrom {module} import {function}\nif __name__ == '__main__':\n"
                   f"    sys.argv[0] = re.sub(r'(-script\\.pyw|\\.exe)?$', '', sys.argv[0])\n"
                   f"    sys.exit({function}())\n")
    return path


# Two fake `jax` packages, first on the path, for a Ctrl-C while the package imports JAX: one raises
# KeyboardInterrupt as it is imported (what Python's SIGINT handler raises there); the other receives a real
# SIGINT inside a weakref callback, where Python's handler's KeyboardInterrupt is printed as "Exception ignored"
# and lost (as it was in JAX's gc callback and importlib's module-lock weakrefs when Ctrl-C was pressed during
# a real `import jax`), and then fails as a fake jax must.
FAKE_JAX = {
    "raised": "raise KeyboardInterrupt\n",
    "in a callback": ("import os, signal, weakref\n\nclass Thing:\n    pass\n\n"
                      "def callback(ref):\n    os.kill(os.getpid(), signal.SIGINT)\n    sum(range(1000))\n\n"
                      "thing = Thing()\nref = weakref.ref(thing, callback)\ndel thing\n"),
}


@pytest.mark.parametrize("command, fake", [(command, fake) for command in ("console script", "python -m")
                                           for fake in FAKE_JAX] + [("importing script", "raised")])
def test_ctrl_c_while_jax_imports_is_one_line_and_exit_code_130(tmp_path, command, fake):
    """Ctrl-C before `main` runs, while the package imports JAX: the command line answers with one line and 130,
    never a traceback nor a lost Ctrl-C; a script that imports evojax_rl gets its KeyboardInterrupt as it came."""
    (tmp_path / "fake" / "jax").mkdir(parents=True)
    (tmp_path / "fake" / "jax" / "__init__.py").write_text(FAKE_JAX[fake])
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path / "fake"), ROOT])}
    argv = {"console script": [sys.executable, wrapper_script(tmp_path), "list"],
            "python -m": [sys.executable, "-m", "evojax_rl", "list"],
            "importing script": [sys.executable, "-c", "import evojax_rl"]}[command]
    done = subprocess.run(argv, env=env, cwd=tmp_path, capture_output=True, text=True, timeout=60,
                          preexec_fn=default_sigint)
    if command == "importing script":
        assert done.returncode != 0 and done.stderr.rstrip().endswith("KeyboardInterrupt"), done.stderr
        assert "while starting" not in done.stderr
        return
    assert (done.returncode, done.stdout, done.stderr) == (
        130, "", "evojax-rl: interrupted (Ctrl-C) while starting; nothing was run\n")
