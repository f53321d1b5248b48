"""A class that is not a planner (no plan), for the open-interface test."""


class NotAPlanner:
    def reset(self, ctx):
        pass
