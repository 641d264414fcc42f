"""The GFC sampler: composed factor scores (Algorithm 1, Eq. S4) and reverse diffusion."""

from gfc.compose.sampling import SampleResult, sample_graph, sample_plan

__all__ = ["SampleResult", "sample_graph", "sample_plan"]
