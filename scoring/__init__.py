"""Scoring: two scorers behind one interface (pose, the default; paper, the published
method), their live and session forms, the student's scale, the accuracy metric."""
