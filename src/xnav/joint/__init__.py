"""Joint orbit estimation: all six elements at once, honest covariances, Cramer-Rao bounds."""
