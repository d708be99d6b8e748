"""survey: targets anchored to a recording's nodes, with surveyed coordinates; spans with their
reference kind and tolerance

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-14 19:40:00

"""
from typing import Sequence, Union

from alembic import op
import sqlalchemy as sa

revision: str = '0003'
down_revision: Union[str, Sequence[str], None] = '0002'
branch_labels: Union[str, Sequence[str], None] = None
depends_on: Union[str, Sequence[str], None] = None


def upgrade() -> None:
    with op.batch_alter_table('target') as b:
        b.add_column(sa.Column('recording_id', sa.Integer(), nullable=True))
        b.add_column(sa.Column('node_index', sa.Integer(), nullable=True))
        b.add_column(sa.Column('x_local', sa.Float(), nullable=True))
        b.add_column(sa.Column('y_local', sa.Float(), nullable=True))
        b.add_column(sa.Column('surveyed_x', sa.Float(), nullable=True))
        b.add_column(sa.Column('surveyed_y', sa.Float(), nullable=True))
        b.add_column(sa.Column('surveyed_z', sa.Float(), nullable=True))
        b.add_column(sa.Column('created_by', sa.String(100), nullable=False, server_default=''))
        b.create_foreign_key('fk_target_recording', 'recording', ['recording_id'], ['id'], ondelete='CASCADE')
        b.create_index('ix_target_recording_id', ['recording_id'])
    with op.batch_alter_table('measurement') as b:
        b.add_column(sa.Column('recording_id', sa.Integer(), nullable=True))
        b.add_column(sa.Column('reference_kind', sa.String(20), nullable=False, server_default='3d'))
        b.add_column(sa.Column('tolerance', sa.Float(), nullable=False, server_default='0.05'))
        b.add_column(sa.Column('created_by', sa.String(100), nullable=False, server_default=''))
        b.create_foreign_key('fk_measurement_recording', 'recording', ['recording_id'], ['id'], ondelete='CASCADE')
        b.create_index('ix_measurement_recording_id', ['recording_id'])


def downgrade() -> None:
    with op.batch_alter_table('measurement') as b:
        b.drop_index('ix_measurement_recording_id')
        b.drop_constraint('fk_measurement_recording', type_='foreignkey')
        for c in ('created_by', 'tolerance', 'reference_kind', 'recording_id'):
            b.drop_column(c)
    with op.batch_alter_table('target') as b:
        b.drop_index('ix_target_recording_id')
        b.drop_constraint('fk_target_recording', type_='foreignkey')
        for c in ('created_by', 'surveyed_z', 'surveyed_y', 'surveyed_x', 'y_local', 'x_local', 'node_index',
                  'recording_id'):
            b.drop_column(c)
