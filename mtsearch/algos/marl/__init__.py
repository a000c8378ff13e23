"""Value-based baselines of paper §5.4 (IQL, VDN, QMIX, QTRAN, MAVEN), PyMARL-style.

Shared pieces: agent (GRU), buffer (padded episodes), controller (ε-greedy), learner (target
nets, double Q, the train step), trainer (episode loop, protocols, results, resume). Each
algorithm module only adds what differs.
"""
