"""Stage 5, results: tables, figures, statistics, the claims' verdicts, the report and the
notebooks' helpers.
"""
