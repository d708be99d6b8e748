"""weak stretches: where the scans did not fix the trajectory

Revision ID: 0005
Revises: 0004
Create Date: 2026-12-16 10:30:00

"""
from typing import Sequence, Union

from alembic import op
import sqlalchemy as sa

revision: str = '0005'
down_revision: Union[str, Sequence[str], None] = '0004'
branch_labels: Union[str, Sequence[str], None] = None
depends_on: Union[str, Sequence[str], None] = None


def upgrade() -> None:
    op.create_table(
        'weak_stretch',
        sa.Column('id', sa.Integer(), nullable=False),
        sa.Column('recording_id', sa.Integer(), nullable=False),
        sa.Column('first_scan', sa.Integer(), nullable=False),
        sa.Column('last_scan', sa.Integer(), nullable=False),
        sa.Column('reasons', sa.JSON(), nullable=False),
        sa.Column('length_m', sa.Float(), nullable=False),
        sa.Column('direction_deg', sa.Float(), nullable=True),
        sa.Column('information', sa.Float(), nullable=True),
        sa.Column('failed_fraction', sa.Float(), nullable=False),
        sa.Column('spread_m', sa.Float(), nullable=False),
        sa.Column('status', sa.String(length=20), nullable=False),
        sa.Column('decided_by', sa.String(length=100), nullable=True),
        sa.Column('decided_at', sa.DateTime(timezone=True), nullable=True),
        sa.Column('note', sa.Text(), nullable=True),
        sa.ForeignKeyConstraint(['recording_id'], ['recording.id'], ondelete='CASCADE'),
        sa.PrimaryKeyConstraint('id'),
    )
    op.create_index('ix_weak_stretch_recording_id', 'weak_stretch', ['recording_id'])


def downgrade() -> None:
    op.drop_index('ix_weak_stretch_recording_id', table_name='weak_stretch')
    op.drop_table('weak_stretch')
