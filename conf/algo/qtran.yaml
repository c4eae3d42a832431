# QTRAN-base (Son et al. 2019): per-UAV utilities act; Q_jt(s, u) on [state, one-hot joint action]
# and V_jt(s); L = L_td + lambda_opt L_opt + lambda_nopt L_nopt (uavtrack_rl.objectives.QTranLoss).
name: qtran
lambda_opt: 1.0
lambda_nopt: 0.1
joint_hidden_units: 64   # [D] width of Q_jt and V_jt (PyMARL's QTRAN: 64)
td_loss: smooth_l1       # [D] L_td only (Huber, as VDN / QMIX / IDQN); L_opt and L_nopt stay squared (paper)
double_q: false          # [D] the target utilities pick u_bar' (the protocol's default for every value-based method)
