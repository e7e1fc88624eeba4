"""A pickle that creates a file when it is loaded: what a planted cache entry could do."""


class RunsCodeWhenLoaded:
    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return open, (self.marker, "w")
