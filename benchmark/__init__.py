"""The ACL benchmark: experiments, launcher, statistics, tables and plots; and the demo."""
