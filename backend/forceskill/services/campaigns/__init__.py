"""Rating campaigns (issue 26): forms, campaigns and their blinded queues, ratings, reliability
and export; docs/campaigns.md says how to run one."""
