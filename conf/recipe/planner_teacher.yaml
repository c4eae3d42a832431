# @package _global_
# [D] Beyond the paper (issue 8): the planner labels every collected state and DQfD's large-margin
# loss pulls each UAV's greedy action toward its label (algo.teacher); the UAVs see the BS's estimate
# and their teammates in their own heading frame (the planner's decision needs both). The reward,
# the physics and the evaluation are the paper's. Use: python train.py algo=zdrl recipe=planner_teacher
env:
  obs:
    include_estimate: true
    include_teammates: true
    frame: body
algo:
  teacher: planner
  teacher_weight: 10.0
train:
  updates_per_batch: 32
