"""Training of the learned global policy: view tables, the privileged teacher, DAgger."""
