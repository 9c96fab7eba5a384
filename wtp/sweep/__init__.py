"""Parameter studies: a study file (study), one case on a worker (case), the engines, the results, the page."""
