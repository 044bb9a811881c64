"""Run reports (written as a run goes) and the figures made from them."""
