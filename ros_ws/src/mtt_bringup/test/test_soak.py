"""The soak's pure parts: the smaps_rollup parser, the growth rule, the sampler, the report and the flags."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from mtt_bringup.soak import (GROWTH_BOUND, Sampler, SoakOptions, format_table, growth, parse_smaps_rollup,
                              pss_kib, report)

#: A smaps_rollup of this kernel's format (Linux 6.x), sizes changed.
ROLLUP = """\
560e70e7a000-7ffe4f2ec000 ---p 00000000 00:00 0                          [rollup]
Rss:               51692 kB
Pss:               43256 kB
Pss_Dirty:         30112 kB
Pss_Anon:          30112 kB
Pss_File:          13144 kB
Shared_Clean:       8540 kB
Private_Dirty:     30112 kB
Swap:                  0 kB
"""


def test_the_parser_reads_every_size_and_skips_the_header():
    sizes = parse_smaps_rollup(ROLLUP)
    assert sizes == {'Rss': 51692, 'Pss': 43256, 'Pss_Dirty': 30112, 'Pss_Anon': 30112, 'Pss_File': 13144,
                     'Shared_Clean': 8540, 'Private_Dirty': 30112, 'Swap': 0}


@pytest.mark.parametrize('text', ['', 'Rss: 12 kB\n', 'Pss: many kB\n', 'not a rollup'])
def test_a_text_without_a_pss_size_is_refused(text):
    with pytest.raises(ValueError, match='smaps_rollup: no Pss line'):
        parse_smaps_rollup(text)


def test_the_pss_of_a_live_process_and_of_none():
    own = pss_kib(os.getpid())
    assert own is not None and 1024 < own < 16 * 1024 * 1024     # between 1 MiB and 16 GiB
    child = subprocess.Popen([sys.executable, '-c', 'pass'])
    child.wait()
    assert pss_kib(child.pid) is None                            # gone (reaped)


def test_the_growth_is_the_peak_after_the_warm_up_over_the_first_sample_from_it():
    samples = [(0, 50), (100, 900), (200, 1000), (250, 1080), (300, 1040)]
    g = growth(samples, 200)
    assert g == {'base_step': 200, 'base_kib': 1000, 'last_kib': 1040, 'max_kib': 1080,
                 'growth': pytest.approx(0.08), 'last_growth': pytest.approx(0.04)}
    # the first sample at or after the warm-up is the base, whatever came before
    assert growth([(0, 10), (205, 500), (300, 400)], 200)['growth'] == 0.0
    assert growth([(0, 10), (205, 500), (300, 400)], 200)['last_growth'] == pytest.approx(-0.2)


@pytest.mark.parametrize('samples, warmup, needle', [
    ([], 0, r'no sample at or after step 0 \(last sample at step None\)'),
    ([(0, 10), (150, 12)], 200, r'no sample at or after step 200 \(last sample at step 150\)'),
    ([(200, 0), (210, 5)], 200, 'the PSS at step 200 is 0 KiB'),
])
def test_growth_without_a_base_is_refused(samples, warmup, needle):
    with pytest.raises(ValueError, match=needle):
        growth(samples, warmup)


@pytest.mark.parametrize('changes, needle', [
    ({'robots': 0}, "--robots: expected an integer >= 1, got 0"),
    ({'robots': 31}, "--robots: expected at most 30 robots, got 31"),
    ({'steps': -5}, "--steps: expected an integer >= 1, got -5"),
    ({'fault_every': 0}, "--fault-every: expected an integer >= 1, got 0"),
    ({'warmup': -1}, "--warmup: expected an integer >= 0, got -1"),
    ({'sample_every': 0}, "--sample-every: expected an integer >= 1, got 0"),
    ({'layout': 'threads'}, "--layout: expected one of process-per-node, in-process, got 'threads'"),
    ({'steps': 205}, r"--steps: expected at least --warmup \+ --sample-every = 210 steps .*, got 205"),
    ({'steps': 300, 'fault_every': 301}, r"--fault-every: expected at most --steps \(300\) steps .*, got 301"),
    ({'seed': 1.5}, "--seed: expected an integer >= 0, got 1.5"),
])
def test_a_bad_option_is_named_with_its_value(changes, needle):
    opts = SoakOptions(**changes)
    with pytest.raises(ValueError, match=needle):
        opts.check()


def test_the_defaults_are_the_issue_s_soak():
    opts = SoakOptions()
    opts.check()
    assert (opts.robots, opts.steps, opts.fault_every, opts.layout, opts.warmup) == \
        (10, 2000, 50, 'process-per-node', 200)


@pytest.mark.parametrize('args, needle', [
    (['--steps', '150'], "--steps: expected at least --warmup + --sample-every = 210 steps"),
    (['--robots', 'ten'], "argument --robots: invalid int value: 'ten'"),
    (['--layout', 'threads'], "--layout: expected one of process-per-node, in-process, got 'threads'"),
])
def test_the_command_refuses_a_bad_flag_before_starting(args, needle, capsys):
    from mtt_bringup.commands.soak import parse_options
    with pytest.raises(SystemExit) as exc:
        parse_options(args)
    assert exc.value.code == 2
    assert needle in capsys.readouterr().err


def test_the_sampler_takes_every_kth_step_while_every_process_lives():
    dead = subprocess.Popen([sys.executable, '-c', 'pass'])
    dead.wait()
    pids = {'robot_0/tracker': os.getpid(), 'recorder': os.getpid()}
    sampler = Sampler(lambda: dict(pids), every=10)
    for done in [0, 0, 3, 10, 11, 24, 31]:
        sampler(done, 40)
    assert [s for s, _ in sampler.samples['recorder']] == [0, 10, 24, 31]
    pids['world'] = dead.pid            # a process gone: no sample of anyone at that step
    sampler(40, 40)
    assert [s for s, _ in sampler.samples['recorder']] == [0, 10, 24, 31]
    assert 'world' not in sampler.samples
    assert [s for s, _ in sampler.times] == [0, 10, 24, 31]


def test_the_report_judges_trackers_and_the_recorder_only():
    sampler = Sampler(lambda: {}, every=10)
    base = 100_000
    sampler.samples = {
        'robot_0/tracker': [(0, 50_000), (200, base), (300, base + 9_000)],           # 9 %: pass
        'recorder': [(0, 50_000), (200, base), (250, base + 10_000), (300, base)],   # peak 10 %: fail
        'world': [(0, 50_000), (200, base), (300, 3 * base)],                        # reported only
    }
    sampler.times = [(0, 0.0), (200, 10.0), (300, 15.0)]
    opts = SoakOptions(robots=1, steps=300, warmup=200)
    doc = report(sampler, opts, {'lockstep_kept': True, 'mean_ospa': 1.0, 'reconfigurations': [{}] * 6}, 20.0)
    p = doc['processes']
    assert (p['robot_0/tracker']['pass'], p['recorder']['pass'], p['world']['pass']) == (True, False, None)
    assert p['recorder']['growth']['growth'] == pytest.approx(GROWTH_BOUND)
    assert doc['pass'] is False and doc['run']['reconfigurations'] == 6
    sampler.samples['recorder'][2] = (250, base + 9_999)
    assert report(sampler, opts)['pass'] is True
    table = format_table(report(sampler, opts))
    assert 'robot_0/tracker' in table and 'reported' in table and table.endswith('after step 200')
    # without a recorder sample the run is not judged complete
    del sampler.samples['recorder']
    assert report(sampler, opts)['pass'] is False
