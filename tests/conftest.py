"""Test configuration: float64 and the CPU XLA flag, before any array is made."""
from gpjax_isp.runtime import configure

configure()
