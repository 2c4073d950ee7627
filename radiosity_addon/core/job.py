"""Bake job API (placeholder signatures; implementation lands with the solver)."""
# BakeJob(scene: SceneInput, settings: BakeSettings)  -- validates, raises BakeInputError
#   .step(budget_seconds: float) -> bool   advance the solve, True once finished
#   .progress -> Progress                   shots, unshot fraction, elapsed, stage
#   .preview_corners() -> (T,3,3) ndarray   partial solution + ambient term, cheap
#   .result() -> BakeResult                 once finished
# bake(scene, settings, progress=None) -> BakeResult
#   progress(Progress) returning False cancels (raises BakeCancelled)
