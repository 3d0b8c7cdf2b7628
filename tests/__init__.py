"""The dls-can test suite: a package, so its helpers import one way (``tests.helpers``)."""
