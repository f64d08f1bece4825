"""The thesis's chapter 6 (Tables 6.1-6.7 and their figures), reproduced from one resumable command.

``python -m benchmarks.thesis TABLE --protocol {thesis,quick,smoke}`` runs what a table still lacks and
appends one JSON row per finished (table, config, seed) to ``benchmarks/results/thesis/<protocol>/rows.jsonl``;
``--report`` rebuilds the markdown tables and the figures from those rows alone. See README.md here.
"""
