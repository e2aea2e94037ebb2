# Estimators (issue 4 and later) are observers built on libgranular; they are
# added here as they land. Nothing in libgranular depends on this directory.
