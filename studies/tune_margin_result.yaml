# The margin tune's candidate gains (benchmarks/study_tune_margin.py --record, from runs/tune_margin_CASE/:
# summary.json and trials.csv of `pbn tune --spec studies/tune_margin_CASE.yaml`), and `previous`: the
# gains config/CASE.yaml held when they were recorded. tools/gen_tuning_docs.py (tuning.candidate) runs
# both through issue 14's checks. Rerun the tune and --record rather than editing this file.
# (previous's hlc.approach_limit and estimator.q_f were added by hand when the approach bound shipped: the
# values config/CASE.yaml held when the tunes ran; --record now records them, study_tune_margin.UNTUNED.)
previous:
  case1:
    hlc.c1: 1.1
    hlc.c2: 0.066
    hlc.kb: 5.0
    hlc.kc: 5.0
    hlc.d1: 70.0
    hlc.d2: 70.0
    llc.kp: 320.0
    llc.kd: 42.0
    llc.lam: 10.0
    hlc.ka: 0.8
    hlc.approach_limit: 0.0
    estimator.q_f: 5.0e-05
  case2:
    hlc.c1: 1.1
    hlc.c2: 0.066
    hlc.kb: 5.0
    hlc.kc: 5.0
    hlc.d1: 70.0
    hlc.d2: 70.0
    llc.kp: 320.0
    llc.kd: 42.0
    llc.lam: 10.0
    hlc.ka: 0.8
    hlc.approach_limit: 0.0
    estimator.q_f: 5.0e-05
candidate:
  case1:
    study: tune-d60b2920ec7c
    spec: studies/tune_margin_case1.yaml
    trial: 87
    trials: 141
    objective: 0.9093250419444519
    baseline_objective: 1.5884999187606523
    best_trial: 87
    best_objective: 0.9093250419444519
    validation: null
    gains:
      hlc.c1: 0.5005464208047493
      hlc.c2: 0.02730737659350599
      hlc.kb: 3.2055988201977414
      hlc.kc: 11.946697210375355
      hlc.d1: 181.1208459181138
      hlc.d2: 62.382793641533986
      llc.kp: 75.47200032351958
      llc.kd: 10.482882039127622
      llc.lam: 7.554591746855049
  case2:
    study: tune-55b4db8859f5
    spec: studies/tune_margin_case2.yaml
    trial: 116
    trials: 138
    objective: 0.7837362021544945
    baseline_objective: 1.3484881697525508
    best_trial: 116
    best_objective: 0.7837362021544945
    validation: null
    gains:
      hlc.c1: 1.0394801517828476
      hlc.c2: 0.028574387190484947
      hlc.kb: 3.1020706534584694
      hlc.kc: 6.59364815570912
      hlc.d1: 60.03405746137744
      hlc.d2: 47.066862010558886
      llc.kp: 886.358629595643
      llc.kd: 16.709043807272447
      llc.lam: 10.646070134023473
local:
  study: tune-0dee38770677
  spec: studies/tune_local_case1.yaml
  trial: 131
  trials: 137
  objective: 0.5970119542850197
  baseline_objective: 0.8093239663419175
  gains:
    hlc.c1: 0.8255897345360156
    hlc.c2: 0.05589413099010711
    hlc.kb: 6.439933923971609
    hlc.kc: 5.905042838233229
    hlc.d1: 90.95307177469917
    hlc.d2: 53.427694854928646
    llc.kp: 260.53594133793604
    llc.kd: 45.90126574314308
    llc.lam: 9.383728464928442
tradeoff:
  tune_margin_case1:
    trials: 141
    base_nominal_rms: 0.18345913227295596
    base_ratio: 3.4114673187147817
    within_1.3: 100
    lowest_nominal_within_1.3: 0.3250798970035616
    lowest_nominal_within_1.3_trial: 133
    as_good_nominal: 1
    best_ratio_as_good_nominal: 3.4114673187147817
    best_ratio_as_good_nominal_trial: 0
    best_ratio_as_good_nominal_change: hlc.c1 x0.8
  tune_margin_case2:
    trials: 138
    base_nominal_rms: 0.17876184622680952
    base_ratio: 3.3453518152791806
    within_1.3: 97
    lowest_nominal_within_1.3: 0.3029269206787445
    lowest_nominal_within_1.3_trial: 38
    as_good_nominal: 1
    best_ratio_as_good_nominal: 3.3453518152791806
    best_ratio_as_good_nominal_trial: 0
    best_ratio_as_good_nominal_change: hlc.c1 x0.8
  tune_local_case1:
    trials: 137
    base_nominal_rms: 0.18345913227295596
    base_ratio: 3.4114673187147817
    within_1.3: 8
    lowest_nominal_within_1.3: 0.38459430904457503
    lowest_nominal_within_1.3_trial: 70
    as_good_nominal: 52
    best_ratio_as_good_nominal: 2.3760257345312485
    best_ratio_as_good_nominal_trial: 127
    best_ratio_as_good_nominal_change: hlc.c2 x0.8
# The HLC gains with the approach bound (hlc.approach_limit), shipped in config/case1.yaml and case2.yaml (both):
# benchmarks/search_approach.py --seed 22 (its docstring: how its start came about), candidate 11, rounded; and
# the LLC's Lambda 40 (matched: kp = 32 Lambda, kd = 32 + Lambda), chosen by hand over Lambda 10-80 after the search
# (`llc`): behind a 50 ms actuator lag Lambda 10 left Case 2 0.09 mm off (docs/tuning.md §4.1).
approach:
  search: benchmarks/search_approach.py --seed 22
  candidate: 11
  llc: Lambda 40 of the matched gains (10 in the search), by hand
  found:
    hlc.kb: 0.16747919617274215
    hlc.kc: 0.18957581240157237
    hlc.d1: 26.535671863625982
    hlc.d2: 38.948609489960816
    hlc.c2: 0.0038760109859338355
    hlc.approach_limit: 0.06315224719702411
    estimator.q_f: 2.118827191459856e-06
  gains:
    hlc.kb: 0.17
    hlc.kc: 0.19
    hlc.d1: 26.5
    hlc.d2: 39.0
    hlc.c2: 0.0039
    hlc.approach_limit: 0.063
    estimator.q_f: 2.0e-06
    llc.kp: 1280.0
    llc.kd: 72.0
    llc.lam: 40.0
