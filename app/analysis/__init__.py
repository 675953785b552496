"""Analysis: the human logs' reader, paper 001's metrics, replay, scene estimation and reports."""
