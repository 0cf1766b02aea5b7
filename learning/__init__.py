"""Policy search (the EPHE family and its peers) with an ask/tell API.

Depends on no other phonebots package: a strategy sees a problem only as "evaluate
these parameter vectors, get returns". The strategies arrive with the policy-search
issue; this package is the place they live.
"""
