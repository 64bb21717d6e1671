"""Pattern generation (section 4): placeholder while the optimiser is written."""


def generate(color, alpha, params, backend, report, *, density=None):
    raise NotImplementedError


def refine(color, alpha, pattern, params, backend, report):
    raise NotImplementedError
