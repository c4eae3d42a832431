# @package _global_
# [D] Beyond the paper (the opt-in recipe): the BS broadcasts its CRLB-greedy planner's suggested
# move (computed from what the BS knows at that slot: the UAVs' reported positions and headings and
# its own last estimate; never the true target) and every UAV sees it as a one-hot in its
# observation (env.obs.planner_hint); the planner labels every collected state and DQfD's
# large-margin loss pulls each UAV's greedy action toward its label (algo.teacher, read from the
# same suggestion). The reward, the physics and the evaluation are the paper's. A recipe never
# changes the budget (the preset's keys); its measured table comes from
#   python train.py algo=zdrl env=s_curve recipe=planner_hint train.updates_per_batch=32
env:
  obs:
    planner_hint: move
algo:
  teacher: planner
  teacher_weight: 10.0
