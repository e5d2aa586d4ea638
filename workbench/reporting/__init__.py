"""What a finished run reads as: success rates with their intervals and paired tests, publication
figures, markdown tables, the return map, and the critic report (a diagnosis that may read the
demos' hidden behaviour labels; no learner does). The page's panels import from here."""
