"""Run analysis: comfort weightings (paper W(s), ISO 2631-1 Wk), ride KPIs and figures."""
