/PROG  DPC_TOFS
/ATTR
OWNER		= MNEDITOR;
COMMENT		= "dpc Tool_Offset move";
PROG_SIZE	= 0;
CREATE		= DATE 24-01-01  TIME 00:00:00;
MODIFIED	= DATE 24-01-01  TIME 00:00:00;
FILE_NAME	= ;
VERSION		= 0;
LINE_COUNT	= 4;
MEMORY_SIZE	= 0;
PROTECT		= READ_WRITE;
TCD:  STACK_SIZE	= 0,
      TASK_PRIORITY	= 50,
      TIME_SLICE	= 0,
      BUSY_LAMP_OFF	= 0,
      ABORT_REQUEST	= 0,
      PAUSE_REQUEST	= 0;
DEFAULT_GROUP	= 1,*,*,*,*;
CONTROL_CODE	= 00000000 00000000;
/MN
   1:  !UNTESTED ON A CONTROLLER ;
   2:  !move_tool: PR[81] = here, ;
   3:  !PR[82] = offset in the tool frame ;
   4:  L PR[81:DPC target] 100mm/sec FINE Tool_Offset,PR[82:DPC tool ofs]    ;
/POS
/END
