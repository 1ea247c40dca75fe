"""The printed run summary: what it counts and what it flags."""

from sim_world.run_summary import format_summary


def test_the_printed_summary_counts_only_decisions_that_changed_the_configuration():
    recs = [{'step': 3, 'robot': 1, 'status': 'no_tgcs', 'epoch': 0, 'previous_epoch': 0},
            {'step': 9, 'robot': 2, 'status': 'optimal', 'epoch': 1, 'previous_epoch': 0, 'added': [[0, 2]]},
            {'step': 12, 'robot': 0, 'status': 'unchanged', 'epoch': 1, 'previous_epoch': 1}]
    summary = {'robots': 3, 'steps': 20, 'seed': 0, 'fusion': 'gmf', 'strategy': 'tc', 'mean_ospa': 1.0,
               'burn_in': 4, 'mean_ospa_after_burn_in': 1.0, 'nmse': 0.1, 'degradations': [{}, {}, {}],
               'reconfigurations': recs, 'wall_s': 2.0}
    text = format_summary(summary)
    assert 'degradations 3, reconfigurations 1 (2 decisions kept the configuration: no_tgcs, unchanged)' in text
    assert 'reconfigurations 1 (' not in format_summary(dict(summary, reconfigurations=recs[1:2]))


def test_the_printed_summary_says_not_proven_for_a_decision_with_a_gap():
    recs = [{'step': 9, 'robot': 2, 'status': 'optimal', 'epoch': 1, 'previous_epoch': 0, 'added': [[0, 2]],
             'gap': 0.0, 'proven': True},
            {'step': 19, 'robot': 1, 'status': 'numerical: solver_error: status InsufficientProgress', 'epoch': 2,
             'previous_epoch': 1, 'added': [[1, 3]], 'gap': 0.1365, 'proven': False},
            {'step': 29, 'robot': 0, 'status': 'optimal', 'epoch': 3, 'previous_epoch': 2, 'added': [[0, 3]],
             'gap': None, 'proven': None}]
    summary = {'robots': 4, 'steps': 30, 'seed': 0, 'fusion': 'gmf', 'strategy': 'rc', 'mean_ospa': 1.0,
               'burn_in': 4, 'mean_ospa_after_burn_in': 1.0, 'nmse': 0.1, 'degradations': [{}, {}, {}],
               'reconfigurations': recs, 'wall_s': 2.0}
    lines = format_summary(summary).splitlines()
    assert any('reconfigurations 3, 1 not proven' in line for line in lines)
    flagged = [line for line in lines if 'not proven' in line and 'step' in line]
    assert len(flagged) == 1 and 'step 19' in flagged[0] and 'gap 0.137 (not proven)' in flagged[0]
    assert 'not proven' not in format_summary(dict(summary, reconfigurations=[recs[0], recs[2]]))


def test_the_printed_summary_names_base_station_outages_and_near_isolating_decisions():
    recs = [{'step': 9, 'robot': 2, 'status': 'optimal', 'epoch': 1, 'previous_epoch': 0, 'added': [[0, 2]],
             'gap': 0.0, 'proven': True, 'near_isolating': True},
            {'step': 19, 'robot': 1, 'status': 'optimal', 'epoch': 2, 'previous_epoch': 1, 'added': [[1, 3]],
             'gap': 0.0, 'proven': True, 'near_isolating': False}]
    summary = {'robots': 4, 'steps': 30, 'seed': 0, 'fusion': 'gmf', 'strategy': 'tc', 'mean_ospa': 1.0,
               'burn_in': 4, 'mean_ospa_after_burn_in': 1.0, 'nmse': 0.1, 'degradations': [{}, {}],
               'reconfigurations': recs, 'wall_s': 2.0,
               'base_station_outages': [{'from_step': 12, 'to_step': 15}, {'from_step': 25, 'to_step': None}]}
    lines = format_summary(summary).splitlines()
    flagged = [line for line in lines if 'near-isolating' in line]
    assert len(flagged) == 1 and 'step 9' in flagged[0]
    # nu = 0 (the paper-literal arms): a disconnected configuration is named as such
    cut = dict(recs[0], disconnected=True)
    line = next(x for x in format_summary(dict(summary, reconfigurations=[cut])).splitlines() if 'step 9' in x)
    assert 'disconnected' in line and 'near-isolating' not in line
    assert '  base station down from step 12, back at step 15 (the configuration in force was kept)' in lines
    assert any(line.startswith('  base station down from step 25, not back') for line in lines)
    assert 'base station down' not in format_summary(dict(summary, base_station_outages=[]))


def test_the_printed_summary_names_a_formation_that_was_infeasible():
    msg = 'infeasible request: target centroid [-97.9, -70.7] is 52.2 m from the box, more than E = 15 m'
    recs = [{'step': 100, 'robot': 4, 'status': 'optimal', 'epoch': 1, 'previous_epoch': 0, 'added': [[2, 4]],
             'adopted': 'strategy', 'formation_feasible': True, 'formation_violation': 0.0,
             'tgcs_outside_box': 6, 'target_source': 'tgcs'},
            {'step': 700, 'robot': 0, 'status': 'formation_infeasible', 'solver_status': 'optimal', 'epoch': 1,
             'previous_epoch': 1, 'added': [], 'adopted': 'previous', 'formation_violation': None,
             'rejected': {'added': [], 'removed': [], 'formation_feasible': False, 'formation_violation': 37.4,
                          'formation_message': msg}},
            {'step': 800, 'robot': 1, 'status': 'optimal', 'epoch': 2, 'previous_epoch': 1, 'added': [[0, 3]],
             'adopted': 'reconnected', 'lost': [4], 'formation_feasible': False, 'formation_violation': 2.5,
             'formation_message': 'no feasible formation found in 3 attempts'}]
    summary = {'robots': 5, 'steps': 900, 'seed': 3, 'fusion': 'gmf', 'strategy': 'tc', 'mean_ospa': 1.0,
               'burn_in': 10, 'mean_ospa_after_burn_in': 1.0, 'nmse': 0.1, 'degradations': [{}, {}, {}],
               'reconfigurations': recs, 'wall_s': 2.0}
    lines = format_summary(summary).splitlines()
    assert any('reconfigurations 2 (1 decisions kept the configuration: formation_infeasible), '
               '1 flown with an infeasible formation' in line for line in lines)
    step = {int(line.split()[1].rstrip(':')): line for line in lines if line.strip().startswith('step ')}
    assert step[100].endswith('formation feasible; 6 T-GC means outside the box left out, target centroid from '
                              'the T-GCs in the box')
    assert ("strategy's configuration not flown: formation infeasible (violation 37.4 m: " + msg +
            '); configuration in force kept') in step[700]
    assert 'flown with an infeasible formation (violation 2.5 m: no feasible formation found' in step[800]
    assert not any('formation violation' in line for line in lines)
