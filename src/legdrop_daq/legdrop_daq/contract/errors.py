"""The contract's exceptions: one base class, one per kind of message."""


class ContractError(ValueError):
    """A message or a value does not follow the legdrop topic contract."""


class BatchError(ContractError):
    """A batch (or work-loop table) is malformed; the message says how."""


class ConditionError(ContractError):
    """A condition string is not a valid legdrop condition."""
