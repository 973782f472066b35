"""Whole-body planning: goal configurations for hand targets, found by CasADi (IPOPT, or SQP with OSQP)."""
