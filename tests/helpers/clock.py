"""A clock the test moves by hand, for code that takes a ``clock`` callable (the simulated arm)."""


class FakeClock:
    def __init__(self, t=100.0):
        self.t = t

    def __call__(self):
        return self.t

    def step(self, dt):
        self.t += dt
